"""The conformance suite over every registered, available plugin (no per-plugin test needed)."""

import dsbench
from dsbench.testing import parametrize_with_checks


@parametrize_with_checks()
def test_conformance(method_cls, check):
    check(method_cls)


def test_every_plugin_is_available_or_says_why():
    for m in dsbench.methods():
        assert m.available or m.reason, f"{m.name} is unavailable without a reason"

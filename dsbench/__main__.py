"""``python -m dsbench`` and the ``dsbench`` script: the command line, with a Ctrl-C that lands
while its modules are still importing stopped by one line (status 130) like one during a run."""

from __future__ import annotations

import sys


def run() -> int:
    """Import the command line and run it; Ctrl-C during the import is one line, not a traceback."""
    try:
        from dsbench.cli import main
    except KeyboardInterrupt:
        print("\ndsbench: interrupted while starting; nothing was run", file=sys.stderr)
        return 130  # dsbench.run.options.EXIT_INTERRUPTED, not importable before the import ends
    return main()


if __name__ == "__main__":
    raise SystemExit(run())

"""Named, recorded protocols: which demos are fitted, which are scored, which samples train what.

A protocol is one explicit object recorded with every result, never scattered constants.
``paper`` is the NEUM authors' own setting (docs/protocol.md): demos 2..7 of each shape, the
energy trained on ``pos[:, 1:-1:20]`` and the original DS on ``pos[:, 40:-1:5]``.

Held-out protocols fit on some demos and score on others: ``lodo-K`` (leave-one-demo-out,
fold K, 1-based like ``demo-K``) fits on every demo of the case but K, with the strides of
``paper``, and scores demo K only. The family name ``lodo`` stands for every fold of a case,
``lodo-1`` .. ``lodo-N`` (:func:`expand_protocol`); each fold of the family gets a seed of its
own, the base seed plus the fold index (:func:`fold_seed`, docs/protocol.md).

Inner folds serve hyperparameter selection (docs/selection.md): ``inner-J-of-P`` fits on the
demos protocol ``P`` fits on less demo J and scores demo J, which must be one of ``P``'s fit
demos; the demos ``P`` holds out are excluded from both sides (``inner-3-of-lodo-2`` fits on
every demo but 2 and 3, scores 3). A selection that only ever runs ``P``'s inner folds never
sees what ``P`` scores on held-out demos (:func:`inner_protocols`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

__all__ = ["Protocol", "PROTOCOLS", "PROTOCOL_FAMILIES", "get_protocol", "expand_protocol",
           "fold_seed", "is_protocol_name", "protocol_seeds", "needs_demo_count", "describe_protocol",
           "family_of", "inner_protocols", "INNER_PREFIX"]


@dataclass(frozen=True)
class Protocol:
    """Selection of the demos fitted and scored, and of the training samples.

    ``demos`` is a (start, stop) slice over the demo list (stop ``None`` = to the end);
    ``held_out`` holds positions (0-based) in that list of demos taken out of the fit and scored
    instead; ``energy_samples`` and ``ds_samples`` are (start, stop, step) slices over each
    demo's samples, with Python slice semantics (``stop = -1`` drops the last, zero-velocity
    sample). Evaluation (SEA, DTWD, E1, E2, ...) runs at full resolution on the held-out demos
    when there are any (:meth:`scored_demos`), else on the fitted demos. ``excluded`` holds
    positions taken out of both (an inner fold's outer held-out demos).
    """

    name: str
    demos: tuple[int | None, int | None]
    energy_samples: tuple[int | None, int | None, int]
    ds_samples: tuple[int | None, int | None, int]
    description: str = ""
    held_out: tuple[int, ...] = ()
    excluded: tuple[int, ...] = ()

    @property
    def holds_out(self) -> bool:
        """True when the scored demos are not the fitted ones."""
        return bool(self.held_out)

    @property
    def fold(self) -> int | None:
        """The 1-based number of the one held-out demo (``lodo-K`` -> K); None otherwise."""
        return self.held_out[0] + 1 if len(self.held_out) == 1 else None

    def _check_held_out(self, n: int) -> None:
        too_far = [i for i in self.held_out if not 0 <= i < n]
        if too_far:
            raise ValueError(
                f"protocol {self.name!r} holds out demo {too_far[0] + 1} but the case has only {n}"
            )
        # a held-out demo comes from the demos the protocol draws on (an inner fold: from its outer
        # protocol's fit demos)
        pool = [i for i in list(range(n))[slice(*self.demos)] if i not in self.excluded]
        stray = [i for i in self.held_out if i not in pool]
        if stray:
            raise ValueError(f"protocol {self.name!r} scores demo {stray[0] + 1}, which is not among "
                             f"the demos it draws on ({[i + 1 for i in pool]})")

    def select_demos(self, n: int) -> list[int]:
        """Positions of the demos a method is fitted on, out of ``n``."""
        self._check_held_out(n)
        idx = [i for i in list(range(n))[slice(*self.demos)]
               if i not in self.held_out and i not in self.excluded]
        if not idx:
            raise ValueError(
                f"protocol {self.name!r} selects demos {self.demos}"
                + (f" less {[i + 1 for i in self.held_out]}" if self.held_out else "")
                + f" but the case has only {n}"
            )
        return idx

    def scored_demos(self, n: int) -> list[int]:
        """Positions of the demos a fitted method is scored on, out of ``n``: the held-out
        demos, or the fitted ones when the protocol holds none out."""
        fitted = self.select_demos(n)  # checks the held-out positions too
        return sorted(self.held_out) if self.held_out else fitted

    def as_dict(self) -> dict:
        return asdict(self)


PROTOCOLS: dict[str, Protocol] = {
    p.name: p
    for p in [
        Protocol(
            "paper",
            demos=(1, None),
            energy_samples=(1, -1, 20),
            ds_samples=(40, -1, 5),
            description="NEUM authors' setting: demos 2..N, energy on pos[:,1:-1:20], "
            "original DS on pos[:,40:-1:5]",
        ),
        Protocol(
            "all-demos",
            demos=(None, None),
            energy_samples=(1, -1, 20),
            ds_samples=(40, -1, 5),
            description="every demo, same sample strides as 'paper'",
        ),
        Protocol(
            "one-shot",
            demos=(-1, None),
            energy_samples=(1, -1, 20),
            ds_samples=(40, -1, 5),
            description="the last demo only (the paper's Fig. 15 'T6'), same strides as 'paper'",
        ),
        Protocol(
            "dense",
            demos=(None, None),
            energy_samples=(None, -1, 1),
            ds_samples=(None, -1, 1),
            description="every demo and every sample but the last (for small synthetic cases)",
        ),
    ]
}

#: protocol families: a name that stands for one protocol per fold of each case
PROTOCOL_FAMILIES: dict[str, str] = {
    "lodo": "every leave-one-demo-out fold of each case, lodo-1..lodo-N (N = the case's demos); "
            "fold K's seed is the base seed + K - 1",
}

#: numbered protocols: prefix -> description of the K-th
NUMBERED = {
    "demo-": "one-shot: demo {k} only, same strides as 'paper'",
    "lodo-": "leave-one-demo-out fold {k}: fit on every demo but {k} (strides of 'paper'), "
             "score on demo {k} only",
}


def _numbered(name: str) -> Protocol | None:
    """``demo-K`` or ``lodo-K`` (K >= 1, the data set's 1-based numbering), else None."""
    for prefix, text in NUMBERED.items():
        rest = name[len(prefix):]
        if name.startswith(prefix) and rest.isdigit() and int(rest) >= 1:
            k, p = int(rest), PROTOCOLS["paper"]
            demos, held_out = ((k - 1, k), ()) if prefix == "demo-" else ((None, None), (k - 1,))
            return Protocol(name, demos=demos, energy_samples=p.energy_samples,
                            ds_samples=p.ds_samples, description=text.format(k=k),
                            held_out=held_out)
    return None


#: prefix of an inner fold's name: ``inner-J-of-P``
INNER_PREFIX = "inner-"


def _inner(name: str) -> Protocol | None:
    """``inner-J-of-P``: protocol P's fit demos less demo J (1-based) fitted, demo J scored, P's
    held-out demos excluded from both; None when ``name`` is not of that form."""
    head, sep, outer_name = name.partition("-of-")
    rest = head[len(INNER_PREFIX):]
    if not (sep and head.startswith(INNER_PREFIX) and rest.isdigit() and int(rest) >= 1):
        return None
    outer = get_protocol(outer_name)
    j = int(rest)
    return Protocol(name, demos=outer.demos, energy_samples=outer.energy_samples,
                    ds_samples=outer.ds_samples, held_out=(j - 1,),
                    excluded=tuple(sorted(set(outer.held_out) | set(outer.excluded))),
                    description=f"inner fold {j} of {outer.name}: fit on {outer.name}'s fit demos "
                                f"but {j}, score on demo {j}")


def inner_protocols(protocol: str | Protocol, n_demos: int) -> list[str]:
    """The inner leave-one-demo-out folds of ``protocol`` on a case of ``n_demos`` demos, one per
    demo it fits on (``paper`` on 7 demos: ``inner-2-of-paper`` .. ``inner-7-of-paper``). None
    of them fits or scores a demo that ``protocol`` holds out."""
    outer = get_protocol(protocol)
    fit = outer.select_demos(n_demos)
    if len(fit) < 2:
        raise ValueError(f"protocol {outer.name!r} fits on {len(fit)} demo(s); inner folds need 2")
    return [f"{INNER_PREFIX}{i + 1}-of-{outer.name}" for i in fit]


def get_protocol(protocol: str | Protocol) -> Protocol:
    """Look a protocol up by name (or pass a :class:`Protocol` through)."""
    if isinstance(protocol, Protocol):
        return protocol
    inner = _inner(protocol) if isinstance(protocol, str) else None
    if inner is not None:
        return inner
    numbered = _numbered(protocol) if isinstance(protocol, str) else None
    if numbered is not None:
        return numbered
    try:
        return PROTOCOLS[protocol]
    except (KeyError, TypeError):
        family = (f"; {protocol!r} is a protocol family (every fold of a case), usable in a study "
                  "or with a case's demo count" if protocol in PROTOCOL_FAMILIES else "")
        raise ValueError(
            f"unknown protocol {protocol!r}; valid protocols: {', '.join(PROTOCOLS)}, "
            f"demo-K (one-shot on demo K), lodo-K (leave demo K out, score on it), "
            f"inner-J-of-P (inner fold J of protocol P){family}"
        ) from None


def is_protocol_name(name: str) -> bool:
    """A protocol or a protocol family by this name exists."""
    if name in PROTOCOL_FAMILIES:
        return True
    try:
        get_protocol(name)
    except ValueError:
        return False
    return True


def describe_protocol(name: str) -> str:
    """One line on a protocol or a protocol family."""
    return PROTOCOL_FAMILIES[name] if name in PROTOCOL_FAMILIES else get_protocol(name).description


def family_of(name: str) -> str:
    """The family a fold belongs to (``lodo-3`` -> ``lodo``); any other protocol's own name."""
    return ("lodo" if get_protocol(name).fold is not None and name.startswith("lodo-")
            and _inner(name) is None else name)


def expand_protocol(name: str, n_demos: int) -> list[str]:
    """The protocols a name stands for on a case of ``n_demos`` demos: a family's folds
    (``lodo`` -> ``lodo-1`` .. ``lodo-N``), else the name itself (checked)."""
    if name == "lodo":
        if n_demos < 2:
            raise ValueError(f"protocol family 'lodo' needs at least 2 demos, the case has {n_demos}")
        return [f"lodo-{k}" for k in range(1, n_demos + 1)]
    return [get_protocol(name).name]


def fold_seed(base_seed: int, protocol: str | Protocol) -> int:
    """The seed a family's fold runs under: ``base_seed + K - 1`` for fold K (``lodo-K``), so
    that no two folds of one base seed share a seed; ``base_seed`` for any other protocol."""
    fold = get_protocol(protocol).fold
    return int(base_seed) + (fold - 1 if fold is not None else 0)


def needs_demo_count(name: str) -> bool:
    """Whether :func:`protocol_seeds` needs the case's demo count for ``name``: a family (to
    expand it) or a numbered protocol (to check that demo K exists)."""
    return name in PROTOCOL_FAMILIES or _numbered(name) is not None or _inner(name) is not None


def protocol_seeds(name: str, n_demos: int | None, seeds: list[int]) -> list[tuple[str, int]]:
    """(protocol, seed) of every job ``name`` stands for on a case of ``n_demos`` demos under the
    base ``seeds``: a protocol under each seed; a family's fold K under ``s + K - 1`` for each
    seed s (:func:`fold_seed`). A protocol that cannot apply to the case (``lodo-8`` on 7
    demos) raises ValueError. ``n_demos`` may be None when :func:`needs_demo_count` is False
    (counting a recorded case's demos means recording it)."""
    if needs_demo_count(name) and n_demos is None:
        raise ValueError(f"protocol {name!r} needs the case's demo count")
    if name in PROTOCOL_FAMILIES:
        return [(fold, fold_seed(s, fold)) for fold in expand_protocol(name, n_demos) for s in seeds]
    if n_demos is not None:
        get_protocol(name).select_demos(n_demos)  # raises when it cannot apply
    return [(get_protocol(name).name, int(s)) for s in seeds]

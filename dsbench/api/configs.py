"""Per-case hyperparameters kept in YAML files under ``dsbench/resources/configs/``, never in code.

Format of a file (every top-level key is a registry method name; an alias is read as the name it
stands for)::

    neum-ds:
      default: {energy__d_H: 2}        # applies to every case
      Snake: {energy__d_H: 10}         # overrides for one case
      _why: "free text: how the values were chosen"
      _selected:                       # written by `python -m dsbench select` (docs/selection.md)
        energy__d_H:
          runs: [{criterion: inner-lodo-sea, protocol: paper, candidates: [2, 10], seeds: [0],
                  command: "python -m dsbench select ...", commit: abc123, date: 2026-01-01}]
          cases: {Snake: {chosen: 10, scores: [612.0, 140.2], demos: [1, 2, 3, 4, 5, 6], run: 0}}

:func:`case_params` merges ``default`` and the case's entry across every file. Keys starting
with ``_`` are never parameters: ``_why`` says how values were chosen, ``_selected`` records a
selection (criterion, candidates with their scores, seeds, demos used, command, commit), read by
:func:`selection_records` and written by :func:`write_selection`.

Where configs apply: ``dsbench run`` (unless ``--no-config``), ``dsbench audit`` and every study
(``dsbench study``) merge them under the given hyperparameters; from Python,
``dsbench.get_method(name, case=...)`` applies them and ``dsbench.get_method(name)`` uses the class
defaults. Given hyperparameters win (:func:`merge_params`): one that replaces a component
(``energy=icnn-energy``) also drops the config's nested values for the component it replaces
(``energy__d_H``), which configured the default component.
"""

from __future__ import annotations

import copy
import functools
import glob
import os
from typing import Any

import yaml

from dsbench.api.registry import canonical_name
from dsbench.resources import CONFIG_DIR

__all__ = ["CONFIG_DIR", "load_configs", "case_params", "merge_params", "selection_records",
           "write_selection", "dump_block", "SELECTED_KEY"]

#: the key of a method's selection records
SELECTED_KEY = "_selected"


@functools.lru_cache(maxsize=64)
def _read(path: str, mtime_ns: int, size: int) -> Any:
    """One parsed file; the key holds its modification time and size, so an edit is re-read (a
    study of 600 jobs asks for every (row, case) and YAML parsing is slow)."""
    with open(path) as f:
        return yaml.safe_load(f) or {}


def load_configs(directory: str = CONFIG_DIR) -> dict[str, dict[str, Any]]:
    """Every file's entries keyed by registry name (a method configured twice is an error)."""
    out: dict[str, dict[str, Any]] = {}
    for path in sorted(glob.glob(os.path.join(directory, "*.yaml"))):
        st = os.stat(path)
        data = copy.deepcopy(_read(path, st.st_mtime_ns, st.st_size))
        if not isinstance(data, dict):
            raise ValueError(f"{path}: expected a mapping of method name -> cases")
        for method, entry in data.items():
            key = canonical_name(method)
            if key in out:
                raise ValueError(f"{path}: method {key!r} is configured in two files or twice")
            out[key] = dict(entry or {})
    return out


def case_params(method: str, case: str, directory: str = CONFIG_DIR) -> dict[str, Any]:
    """Hyperparameters for ``method`` on ``case``: the file's ``default`` updated by the case's."""
    entry = load_configs(directory).get(canonical_name(method), {})
    params = dict(entry.get("default") or {})
    params.update(entry.get(case) or {})
    return params


def merge_params(base: dict[str, Any], given: dict[str, Any]) -> dict[str, Any]:
    """``base`` (a config) updated by ``given``; a key of ``given`` that sets a whole value
    (``energy``) drops ``base``'s nested keys below it (``energy__d_H``)."""
    out = {k: v for k, v in base.items()
           if not any(k.startswith(g + "__") for g in given if "__" not in g)}
    out.update(given)
    return out


def selection_records(method: str, case: str, directory: str = CONFIG_DIR) -> list[dict[str, Any]]:
    """How ``method``'s values on ``case`` were selected: one flat record per selected
    hyperparameter (``param``, ``chosen``, ``scores``, ``demos`` and the run's ``criterion``,
    ``protocol``, ``candidates``, ``seeds``, ``command``, ``commit``, ``date``); [] for none."""
    entry = load_configs(directory).get(canonical_name(method), {})
    out = []
    for param, sel in (entry.get(SELECTED_KEY) or {}).items():
        rec = (sel.get("cases") or {}).get(case)
        if rec is None:
            continue
        run = sel["runs"][rec["run"]]
        out.append({"param": param, **run, **{k: v for k, v in rec.items() if k != "run"}})
    return out


def _block_span(lines: list[str], key: str) -> tuple[int, int] | None:
    """[start, stop) of the top-level block ``key:`` in a YAML file's lines (up to the next line
    at column 0 that is not blank: a key or a comment), trailing blank lines excluded."""
    start = next((i for i, ln in enumerate(lines) if ln.rstrip("\n").split(":", 1)[0] == key
                  and ln.startswith(key + ":")), None)
    if start is None:
        return None
    stop = start + 1
    while stop < len(lines) and (not lines[stop].strip() or lines[stop][0] in " \t"):
        stop += 1
    while stop > start + 1 and not lines[stop - 1].strip():
        stop -= 1
    return start, stop


class _BlockDumper(yaml.SafeDumper):
    """The layout of the hand-written config files: a short mapping of scalars on one line
    (``Snake: {energy__l2: 0.01}``), lists of scalars on one line, a long text folded (``>-``),
    everything else in block style."""


def _is_scalar(v: Any) -> bool:
    return not isinstance(v, (dict, list, tuple))


def _represent_dict(dumper: yaml.SafeDumper, data: dict) -> yaml.Node:
    flat = all(_is_scalar(v) or (isinstance(v, list) and all(map(_is_scalar, v)))
               for v in data.values())
    short = flat and len(yaml.safe_dump(data, default_flow_style=True, width=10**6)) <= 90
    return dumper.represent_mapping("tag:yaml.org,2002:map", data.items(), flow_style=short)


def _represent_list(dumper: yaml.SafeDumper, data: list) -> yaml.Node:
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data,
                                     flow_style=all(map(_is_scalar, data)))


def _represent_str(dumper: yaml.SafeDumper, data: str) -> yaml.Node:
    style = ">" if len(data) > 80 and "\n" not in data else None
    return dumper.represent_scalar("tag:yaml.org,2002:str", data, style=style)


_BlockDumper.add_representer(dict, _represent_dict)
_BlockDumper.add_representer(list, _represent_list)
_BlockDumper.add_representer(str, _represent_str)


def dump_block(data: dict) -> str:
    """``data`` as YAML in the layout of the config files (:class:`_BlockDumper`)."""
    return yaml.dump(data, Dumper=_BlockDumper, sort_keys=False, width=100, allow_unicode=True)


def write_selection(path: str, method: str, param: str, run: dict[str, Any],
                    cases: dict[str, dict[str, Any]]) -> None:
    """Write a selection into the config file ``path``: each case's chosen value (an entry only
    where it differs from the method's ``default``; the value is dropped from the case's entry
    otherwise) and the record under ``_selected.<param>`` (``run``: criterion, protocol,
    candidates, seeds, command, commit, date; ``cases``: chosen, scores, demos per case). Only
    the method's block is rewritten; every other line of the file is kept as it is."""
    with open(path) as f:
        text = f.read()
    data = yaml.safe_load(text) or {}
    key = next((k for k in data if canonical_name(k) == canonical_name(method)), method)
    entry = dict(data.get(key) or {})
    default = (entry.get("default") or {}).get(param)
    for case, rec in cases.items():
        own = {k: v for k, v in (entry.get(case) or {}).items() if k != param}
        if rec["chosen"] != default:
            own[param] = rec["chosen"]
        if own:
            entry[case] = own
        else:
            entry.pop(case, None)
    selected = dict(entry.pop(SELECTED_KEY, None) or {})
    sel = dict(selected.get(param) or {"runs": [], "cases": {}})
    runs, recs = list(sel["runs"]), dict(sel["cases"])
    if run not in runs:
        runs.append(run)
    for case, rec in cases.items():
        recs[case] = {**rec, "run": runs.index(run)}
    used = sorted({r["run"] for r in recs.values()})  # drop runs no case refers to any more
    sel = {"runs": [runs[i] for i in used],
           "cases": {c: {**r, "run": used.index(r["run"])} for c, r in recs.items()}}
    selected[param] = sel
    why = entry.pop("_why", None)
    entry = {**entry, **({"_why": why} if why is not None else {}), SELECTED_KEY: selected}
    block = dump_block({key: entry}).splitlines(keepends=True)
    lines = text.splitlines(keepends=True)
    span = _block_span(lines, key)
    if span is None:
        lines += (["\n"] if lines and lines[-1].strip() else []) + block
    else:
        lines[span[0]:span[1]] = block
    out = "".join(lines)
    yaml.safe_load(out)  # never write a file the loader cannot read
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write(out)
    os.replace(tmp, path)

"""How an evaluation's records name a learned agent: by its model's path relative to the records'
folder (:func:`record_name`), read back from that folder (:func:`resolve_controller`), so that the
records name the same file wherever the folders are moved or cloned together; records that name the
same model by an older path are renamed on ``--resume`` (:func:`renamed`)."""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path
from typing import Any, Sequence

from ..agents.specs import LEARNED, ControllerSpec, parse_controller


def _learned_parts(text: str) -> tuple[str, str, str] | None:
    """``(algo, path, shield suffix)`` of a learned agent's spec ``ALGO:PATH[+shield...]`` (split as
    :func:`~dfmpc.agents.specs.parse_controller` does), ``None`` for the other specs."""
    core, sep, tail = text.strip().rpartition("+shield")
    if not sep:
        core, tail = text.strip(), ""
    base, colon, path = core.partition(":")
    if base not in LEARNED or not colon or not path:
        return None
    return base, path, sep + tail


def record_name(controller: str | ControllerSpec, out: str | Path, relative_to: str | Path | None = None) -> str:
    """The name the records of an evaluation in ``out`` give ``controller``: a learned agent's relative
    model path, read from ``relative_to`` (default: the working directory), restated relative to
    ``out``; an absolute path (the user's own input) and the other specs as given."""
    text = controller.text if isinstance(controller, ControllerSpec) else str(controller)
    parts = _learned_parts(text)
    if parts is None or Path(parts[1]).is_absolute():
        return text.strip()
    algo, path, tail = parts
    # abspath normalizes too: "evaluation/../runs" is "runs" even before "evaluation" exists
    model = os.path.abspath(os.path.join(os.fspath(relative_to) if relative_to is not None else os.getcwd(), path))
    try:
        rel = os.path.relpath(model, os.path.abspath(out))
    except ValueError:  # another drive than ``out`` (Windows): no relative path exists
        return f"{algo}:{model}{tail}"
    return f"{algo}:{Path(rel).as_posix()}{tail}"


def resolve_controller(name: str, folder: str | Path) -> ControllerSpec:
    """The spec of a controller as the records in ``folder`` name it (:func:`record_name`): a relative
    model path is read from ``folder``; ``text`` stays the name, ``path`` is the model file's absolute
    path (the workers load it whatever their working directory)."""
    parts = _learned_parts(name)
    if parts is None:
        return parse_controller(name)
    algo, path, tail = parts
    # normalized: ``folder`` need not exist yet (``../runs/...`` of an evaluation folder not yet made)
    spec = parse_controller(f"{algo}:{os.path.normpath(os.path.join(os.path.abspath(folder), path))}{tail}")
    return replace(spec, text=name.strip(), path=os.path.abspath(spec.path) if spec.path else None)


def _model_key(text: str, folder: str | Path) -> tuple[str, str] | None:
    """The model file (absolute, normalized) and shield suffix a learned spec names, its relative path
    read from ``folder``; ``None`` for the other specs."""
    parts = _learned_parts(text)
    if parts is None:
        return None
    _, path, tail = parts
    model = os.path.abspath(os.path.join(os.fspath(folder), path))
    if os.path.isdir(model):
        model = os.path.join(model, "model.zip")
    return os.path.normcase(os.path.normpath(model)), tail


def renamed(records: list[dict[str, Any]], specs: Sequence[ControllerSpec], out: Path) -> list[dict[str, Any]]:
    """``records`` with the agents that ``specs`` name otherwise renamed as ``specs`` name them.  Records
    written before the names were relative to ``out`` hold the path as given (relative to the working
    directory, or absolute: an experiment's): the same model file and shield is the same agent, so its
    evaluated episodes are kept on ``--resume`` instead of run again."""
    names = {s.text for s in specs}
    keys = {k: s.text for s in specs if s.learned and (k := _model_key(s.text, out)) is not None}
    if not keys:
        return records
    out_records = []
    for r in records:
        name = r.get("controller", "")
        if name not in names:
            key = _model_key(name, os.getcwd())  # an older record: relative to where it was run, or absolute
            if key in keys:
                r = {**r, "controller": keys[key]}
        out_records.append(r)
    return out_records

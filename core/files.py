"""The one writer of result files: output folders and atomic writes.

Every command writes its results through :func:`write_atomic` (a temporary file next to the
target, then an atomic rename), so an interrupted run never leaves a half-written file, and
creates its output folder with :func:`out_dir` only after its inputs were validated.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any, Callable

from .errors import ValidationError


def out_dir(
    path: str | Path, field: str = "--out", resume: bool = False, overwrite: bool = False, can_resume: bool = True
) -> Path:
    """Create the output folder; an unwritable one is a :class:`ValidationError` naming ``field``.

    A folder that already holds files is refused (nothing is lost or mixed without a word) unless
    ``resume`` (the command continues what is there) or ``overwrite`` (the command replaces its own
    results there; other files stay) is given; the error says what the folder holds and, for a
    command that cannot continue (``can_resume=False``), offers ``--overwrite`` only.
    :func:`clear` removes a command's own outputs.
    """
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise ValidationError(field, "a folder", str(out), "it is a file")
    held = sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) if out.is_dir() else []
    if held and not resume and not overwrite:
        shown = ", ".join(held[:3]) + (f" and {len(held) - 3} more" if len(held) > 3 else "")
        how = (
            "give --resume to continue or --overwrite to replace this command's files"
            if can_resume
            else ("give --overwrite to replace this command's files (other files stay)")
        )
        raise ValidationError(field, "an empty or new folder", str(out), f"it holds {shown}: {how}")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise ValidationError(field, "a writable directory", str(out), exc.strerror or str(exc)) from None
    return out


def clear(out: Path, names: tuple[str, ...]) -> None:
    """Remove the files and folders ``names`` of ``out`` (a command's own outputs, on ``--overwrite``)."""
    for name in names:
        target = out / name
        if target.is_dir() and not target.is_symlink():
            shutil.rmtree(target)
        elif target.exists() or target.is_symlink():
            target.unlink()


def write_atomic(path: str | Path, content: str | bytes | Callable[[Path], Any]) -> Path:
    """Write ``content`` to ``path`` atomically.

    ``content`` is text, bytes, or a callable that writes the temporary path it is given (a figure's
    ``savefig``, an SB3 model's ``save``); the temporary file keeps the target's suffix, which such
    writers use to pick the format.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    if callable(content):
        content(tmp)
    else:
        with open(tmp, "wb") as fh:
            fh.write(content if isinstance(content, bytes) else content.encode())
            fh.flush()
            os.fsync(fh.fileno())
    os.replace(tmp, path)
    return path


def write_json(path: str | Path, data: Any) -> Path:
    """``write_atomic`` of indented JSON (numpy scalars as floats)."""
    return write_atomic(path, json.dumps(data, indent=2, default=_plain))


def _plain(value: Any) -> Any:
    """numpy arrays and scalars as plain lists and numbers (booleans stay booleans)."""
    if hasattr(value, "tolist"):  # ndarray, np.floating, np.integer, np.bool_
        return value.tolist()
    return float(value)


def replace_block(path: str | Path, name: str, text: str) -> None:
    """Write ``text`` between the ``<!-- NAME:begin -->`` and ``<!-- NAME:end -->`` markers of the file
    ``path`` (a README whose tables are generated from committed results); exactly one such block
    must be there."""
    import re

    path = Path(path)
    content = path.read_text()
    begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
    new, n = re.subn(
        re.escape(begin) + ".*?" + re.escape(end), lambda _: f"{begin}\n{text}\n{end}", content, flags=re.S
    )
    if n != 1:
        raise ValidationError(str(path), f"one {name}:begin/{name}:end block", f"{n} blocks")
    path.write_text(new)


def print_or_replace_block(text: str, path: str | Path | None, name: str) -> None:
    """A generated table: printed without a ``path``, else written into its ``name`` block there
    (:func:`replace_block`)."""
    if path is None:
        print(text)
    else:
        replace_block(path, name, text)

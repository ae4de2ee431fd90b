"""Rewrite committed records so that they name paths relative to their own folder.

Records written on a machine name its folders: an evaluation names its agents ``ppo:<the machine's
experiment folder>/runs/ppo/uniform/seed0/model.zip``, a run's ``run.json`` its ``out``, a model's
``data`` member its ``tensorboard_log``, a calibration its scenario files.  In a clone those paths
name nothing.  This script replaces each absolute prefix by

* the path, relative to the rewritten file's folder, of the committed folder it stands for
  (``../runs/ppo/uniform/seed0/model.zip`` in ``evaluation/results.json``, ``"out": "."`` in a run's
  ``run.json``, ``"tensorboard_log": "tb"`` in its ``model.zip``), or
* a placeholder (:data:`PLACEHOLDERS`) for what the repository does not hold.

Which committed folder a prefix stands for is read from the records where they say it
(:func:`derived_prefixes`: an ``experiment.json`` names its runs ``<out>/runs/<key>``, a training
``run.json`` its own folder, a ``calibration.json`` the scenario files in its ``scenarios/``) and
else from :data:`TABLE`, each entry with how it was established.  Nothing but those prefixes
changes: text is replaced in place (a CSV cell, a JSON string, a Markdown line keep their bytes
around the path), ``*.jsonl.gz`` files are recompressed with their header's name and time, and a
model zip gets a new ``data`` member, every other member copied with its bytes and metadata.

Usage::

    python benchmarks/relative_records.py                    # rewrite the tracked files under docs/
    python benchmarks/relative_records.py --check            # each against its version at HEAD
    python benchmarks/relative_records.py --check --against REV_OR_FOLDER
    python benchmarks/relative_records.py --root DIR --map PREFIX=FOLDER [FILES ...]

``--check`` needs no mapping: for every file that differs from its original it parses both (JSON,
JSON lines, CSV, Markdown and text line by line, a zip member by member) and requires every value
but the path strings to be equal (numbers exactly), each absolute path to have become a relative
path or a placeholder with the same tail (``runs/ppo/uniform/seed0/model.zip``), one replacement per
prefix over all files, every relative path to name something that exists (but TensorBoard's ``tb``
folders, never committed), and no absolute path to be left in any file.  It exits 1 otherwise.
"""

from __future__ import annotations

import argparse
import copy
import csv
import gzip
import io
import json
import math
import os
import re
import subprocess
import sys
import zipfile
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any, Iterable, Sequence

ROOT = Path(__file__).resolve().parents[1]
#: The files the script reads and writes.
SUFFIXES = (".json", ".jsonl", ".jsonl.gz", ".csv", ".md", ".zip")
#: The member of an SB3 model zip that holds its attributes as JSON (``tensorboard_log`` among them).
SB3_DATA = "data"

#: An absolute path of a user's machine: a POSIX path under a home, scratch or work root, or a
#: Windows drive.  The root must start a token (not ``m/s``, not the path part of a URL).
ABSOLUTE = re.compile(
    r"(?<![\w.~/\\-])(?:/(?:work|tmp|root|home|Users)/|[A-Z]:(?:\\\\?|/)(?=\w))[^\s\"'`,;:|()\[\]{}<>+*?]*"
)
#: Where a path ends inside a string: a spec goes on after it (``:pair=0``, ``+shield``).
_PATH_TAIL = r"[^\s\"'`,;:|()\[\]{}<>+*?]*"

#: Placeholders for what the repository does not hold: the first component of a rewritten path.
PLACEHOLDERS = {
    # docs/replay.md: the CommonRoad US-101 files, which a user downloads into a folder us101
    "us101": "the CommonRoad US-101 data folder a user downloads (docs/replay.md)",
    # temporary folders (tempfile's) of benchmark runs, removed when the run ended
    "<tmp>": "a temporary folder, removed after the run",
    # a run whose folder was lost with its machine before it was committed (docs/shields.md)
    "<lost>": "the folder of a run lost with its machine, never committed",
}


@dataclass(frozen=True)
class Prefix:
    """An absolute prefix (a regex of the path after its leading ``/``) and what replaces it: a folder
    of the repository (relative to the root) or a placeholder of :data:`PLACEHOLDERS`."""

    pattern: str
    target: str
    how: str

    @property
    def placeholder(self) -> bool:
        return self.target in PLACEHOLDERS

    @property
    def literal(self) -> str | None:
        """The prefix itself (with its leading ``/``) when the pattern is a plain path, else ``None``."""
        if not re.fullmatch(r"(?:\\.|[^\\\[\](){}.*+?^$|])*", self.pattern):
            return None
        return "/" + re.sub(r"\\(.)", r"\1", self.pattern)

    @property
    def label(self) -> str:
        return self.literal or f"/{self.pattern} (a pattern)"


#: Prefixes that no record maps to its folder, each with how it was established.  The absolute
#: prefix is spelled without its leading slash (a regex), so that the repository's own files hold no
#: absolute path, this table's included (tests/test_records_travel.py checks every tracked file).
TABLE = (
    Prefix(
        r"work/exp-goal/out20k",
        "docs/experiments/shielded-rl",
        # the 20k evaluation (experiment.json's commit df4ea40, its evaluation/run.json's too) ran in a
        # copy of the grid's folder, whose runs experiment.json names work/exp-goal/out: its records
        # name exactly the 24 runs of that experiment.json as <prefix>/runs/<key>/model.zip; each
        # committed model's dfmpc.json has the seed of its key and the steps of its run.json; and the
        # committed models re-run the records' episodes exactly (the README's 60 episodes at 85d571f,
        # five of them in tests/test_published.py)
        "the 20k evaluation's copy of the grid: its 24 runs, whose committed models re-run its records",
    ),
    Prefix(
        r"work/rl100k-be7f559/out",
        "<lost>",
        # docs/shields.md and experiments/shielded-rl-100k/README.md: the first 100k grid (at
        # be7f559) was lost with its machine before it was committed.  Its ppo-shield-beta seed 0 is
        # not the committed one of shielded-rl-100k: on the same 100 episodes (seed 31000) the
        # records differ (0.63 % against 1.53 % violating uniform steps without the shield)
        "the first 100k grid, lost before it was committed (docs/shields.md)",
    ),
    Prefix(
        r"tmp/us101",
        "us101",
        # docs/replay.md: the two CommonRoad US-101 scenario files, fetched there and not committed
        # (no tracked file but the results under docs/replay/us101/ names US-101)
        "CommonRoad data, not committed (docs/replay.md)",
    ),
    Prefix(
        r"tmp/tmp[a-z0-9_]{8}",
        "<tmp>",
        # tempfile's names (tmp + 8 characters): experiments/bench.py's bench_ppo trains in a
        # tempfile.TemporaryDirectory(), removed when it returns; docs/bench/ keeps the run's summary
        "the temporary folders of the benchmark's training runs, removed afterwards",
    ),
)


# ----------------------------------------------------------------------------- files
def _kind(path: Path | str) -> str:
    """The suffix of :data:`SUFFIXES` that ``path`` ends with, ``""`` for a file the script leaves alone."""
    return next((suffix for suffix in SUFFIXES if str(path).endswith(suffix)), "")


def candidate_files(root: Path, under: str = "docs") -> list[Path]:
    """The record files under ``root/under``: the tracked ones in a git work tree, else all of them."""
    base = root / under
    try:
        out = subprocess.run(
            ["git", "-C", str(root), "ls-files", "-z", "--", under],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
        files = [root / p for p in out.split("\0") if p]
    except (OSError, subprocess.CalledProcessError):
        files = [p for p in base.rglob("*") if p.is_file()]
    return sorted(p for p in files if _kind(p) and p.is_file())


def _texts(kind: str, blob: bytes) -> dict[str, str]:
    """The text parts of a file: the whole text, or a model zip's ``data`` member."""
    if kind == ".zip":
        with zipfile.ZipFile(io.BytesIO(blob)) as zf:
            if SB3_DATA not in zf.namelist():
                return {}
            return {SB3_DATA: zf.read(SB3_DATA).decode("utf-8")}
    if kind == ".jsonl.gz":
        return {"": gzip.decompress(blob).decode("utf-8")}
    return {"": blob.decode("utf-8")}


def _gzip_like(original: bytes, text: str) -> bytes:
    """``text`` gzipped with the header of ``original`` (its file name and time; its level, 9 or 6)."""
    flags, mtime, xfl = original[3], int.from_bytes(original[4:8], "little"), original[8]
    name = ""
    if flags & 0x08:  # FNAME, after FEXTRA when there is one
        start = 10 + (2 + int.from_bytes(original[10:12], "little") if flags & 0x04 else 0)
        name = original[start : original.index(b"\0", start)].decode("latin-1")
    buf = io.BytesIO()
    with gzip.GzipFile(filename=name, mode="wb", fileobj=buf, compresslevel=9 if xfl == 2 else 6, mtime=mtime) as gz:
        gz.write(text.encode("utf-8"))
    return buf.getvalue()


def _zip_with_data(original: bytes, data: str) -> bytes:
    """``original`` with a new ``data`` member; the other members' bytes and metadata as they were."""
    buf = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(original)) as src, zipfile.ZipFile(buf, "w") as dst:
        dst.comment = src.comment
        for info in src.infolist():
            body = data.encode("utf-8") if info.filename == SB3_DATA else src.read(info)
            dst.writestr(copy.copy(info), body, compress_type=info.compress_type)
    return buf.getvalue()


def _write_atomic(path: Path, blob: bytes) -> None:
    tmp = path.with_name(path.name + ".rewrite.tmp")
    tmp.write_bytes(blob)
    os.replace(tmp, path)


# ----------------------------------------------------------------------------- the mapping
def _strings(value: Any) -> Iterable[str]:
    if isinstance(value, str):
        yield value
    elif isinstance(value, dict):
        for k, v in value.items():
            yield k
            yield from _strings(v)
    elif isinstance(value, list):
        for v in value:
            yield from _strings(v)


def _is_absolute(path: str) -> bool:
    return bool(ABSOLUTE.fullmatch(path))


def derived_prefixes(root: Path, files: list[Path]) -> list[Prefix]:
    """The prefixes the records map to their own folders:

    * ``experiment.json``: its runs' ``out`` is ``<prefix>/runs/<key>`` (``dfmpc experiment``'s layout),
      so ``<prefix>`` is the experiment's folder;
    * a training ``run.json`` (next to its ``model.zip`` or ``episodes.csv``): ``out`` is its folder;
    * ``calibration.json``: its rows' ``scenario`` is ``<prefix>/scenarios/<name>`` with ``<name>``
      committed in its ``scenarios/``, so ``<prefix>`` is the calibration's folder."""
    found: list[Prefix] = []

    def add(prefix: str, folder: Path, how: str) -> None:
        target = folder.relative_to(root).as_posix()
        found.append(Prefix(re.escape(prefix.removeprefix("/")), target, how))

    for path in files:
        if path.name not in ("experiment.json", "run.json", "calibration.json"):
            continue
        try:
            doc = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if not isinstance(doc, dict):
            continue
        rel = path.relative_to(root).as_posix()
        if path.name == "experiment.json" and isinstance(doc.get("runs"), dict):
            for key, run in doc["runs"].items():
                out = run.get("out") if isinstance(run, dict) else None
                tail = f"/runs/{key}"
                if isinstance(out, str) and _is_absolute(out) and out.endswith(tail):
                    add(out[: -len(tail)], path.parent, f"{rel}: runs[{key!r}].out")
        elif path.name == "run.json":
            out = doc.get("out")
            trained = (path.parent / "model.zip").is_file() or (path.parent / "episodes.csv").is_file()
            if isinstance(out, str) and _is_absolute(out) and trained:
                add(out, path.parent, f"{rel}: out")
        elif path.name == "calibration.json":
            for row in doc.get("rows", []):
                scenario = row.get("scenario") if isinstance(row, dict) else None
                if not isinstance(scenario, str) or not _is_absolute(scenario) or "/scenarios/" not in scenario:
                    continue
                prefix, _, name = scenario.rpartition("/scenarios/")
                if (path.parent / "scenarios" / name).is_file():
                    add(prefix, path.parent, f"{rel}: rows[].scenario in its scenarios/")
    return found


def mapping(root: Path, files: list[Path], extra: Sequence[Prefix] = ()) -> list[Prefix]:
    """The derived prefixes, :data:`TABLE` and ``extra`` (``--map``), one target per prefix (else
    ``ValueError``), the longest first.  A prefix inside another one (a run's folder in its
    experiment's) must map to the same place (else ``ValueError``: the records disagree) and is left
    out, as the other one covers it."""
    chosen: dict[str, Prefix] = {}
    for p in [*derived_prefixes(root, files), *TABLE, *extra]:
        if p.pattern in chosen and chosen[p.pattern].target != p.target:
            raise ValueError(
                f"prefix {p.label}: {chosen[p.pattern].target} ({chosen[p.pattern].how}) or {p.target} ({p.how})"
            )
        chosen.setdefault(p.pattern, p)
    for p in extra:  # a table entry's folder is checked where it is used (a tree may hold only part of docs/)
        if not p.placeholder and not (root / p.target).is_dir():
            raise ValueError(f"prefix {p.label} -> {p.target}: no such folder under {root}")
    kept = []
    for p in chosen.values():
        outer = [
            q
            for q in chosen.values()
            if q is not p and p.literal and q.literal and p.literal.startswith(q.literal.rstrip("/") + "/")
        ]
        for q in outer:
            assert p.literal and q.literal
            inner = p.literal[len(q.literal.rstrip("/")) + 1 :]
            if q.placeholder or p.target != f"{q.target}/{inner}":
                raise ValueError(f"prefix {p.label} -> {p.target} ({p.how}), but {q.label} -> {q.target} ({q.how})")
        if not outer:
            kept.append(p)
    return sorted(kept, key=lambda p: len(p.pattern), reverse=True)


# ----------------------------------------------------------------------------- the rewrite
@dataclass
class Rewriter:
    root: Path
    prefixes: list[Prefix]
    #: (prefix pattern, target) -> replacements made
    used: dict[tuple[str, str], int] = field(default_factory=dict)
    #: relative paths written that name nothing in the tree
    missing: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._regex = [
            (p, re.compile(r"(?<![\w.~/\\-])/(?:" + p.pattern + r")(?P<tail>(?:/" + _PATH_TAIL + r")?)(?![\w.-])"))
            for p in self.prefixes
        ]

    def text(self, text: str, folder: Path, where: str) -> str:
        """``text`` with every mapped prefix replaced, relative to ``folder`` (the file's)."""
        for prefix, regex in self._regex:

            def repl(m: re.Match[str], prefix: Prefix = prefix) -> str:
                tail = m["tail"].strip("/")
                self.used[(prefix.pattern, prefix.target)] = self.used.get((prefix.pattern, prefix.target), 0) + 1
                if prefix.placeholder:
                    return f"{prefix.target}/{tail}" if tail else prefix.target
                full = self.root / prefix.target / tail
                if not full.exists() and PurePosixPath(tail).name != "tb":
                    self.missing.append(f"{where}: {m[0]} -> {full.relative_to(self.root).as_posix()}")
                return Path(os.path.relpath(full, folder)).as_posix()

            text = regex.sub(repl, text)
        return text

    def file(self, path: Path) -> tuple[bytes | None, dict[str, str]]:
        """The rewritten bytes of ``path`` (``None`` when nothing changes) and its text parts after."""
        kind = _kind(path)
        blob = path.read_bytes()
        where = path.relative_to(self.root).as_posix()
        parts = _texts(kind, blob)
        new = {k: self.text(v, path.parent, where) for k, v in parts.items()}
        if new == parts:
            return None, new
        if kind == ".zip":
            return _zip_with_data(blob, new[SB3_DATA]), new
        if kind == ".jsonl.gz":
            return _gzip_like(blob, new[""]), new
        return new[""].encode("utf-8"), new


def rewrite(root: Path, files: list[Path], extra: Sequence[Prefix] = (), dry_run: bool = False) -> dict[str, Any]:
    """Rewrite ``files`` in place (not with ``dry_run``); what was done: the files, the prefixes and
    how often each was replaced, the relative paths that name nothing, the absolute paths left."""
    rw = Rewriter(root, mapping(root, files, extra))
    changed, left = [], []
    for path in files:
        blob, texts = rw.file(path)
        left += _absolute_in(path.relative_to(root).as_posix(), texts)
        if blob is not None:
            changed.append(path.relative_to(root).as_posix())
            if not dry_run:
                _write_atomic(path, blob)
    return {"rewritten": changed, "prefixes": rw.prefixes, "used": rw.used, "missing": rw.missing, "left": left}


def _absolute_in(where: str, texts: dict[str, str]) -> list[str]:
    return [f"{where}{'!' + p if p else ''}: {m[0]}" for p, text in texts.items() for m in ABSOLUTE.finditer(text)]


def absolute_paths(root: Path, files: list[Path]) -> list[str]:
    """``file: path`` for every absolute path in the text parts of ``files``."""
    return [x for p in files for x in _absolute_in(p.relative_to(root).as_posix(), _texts(_kind(p), p.read_bytes()))]


# ----------------------------------------------------------------------------- the check
class Mismatch(Exception):
    pass


@dataclass
class Checker:
    """Compares a file with its original: equal but for the path strings (see the module docstring)."""

    root: Path
    #: an original prefix -> what replaced it (a repository folder or a placeholder), over all files
    seen: dict[str, tuple[str, str]] = field(default_factory=dict)
    strings: int = 0
    paths: int = 0

    def string(self, old: str, new: str, folder: Path, where: str) -> None:
        if old == new:
            return
        pieces = ABSOLUTE.split(old)
        tokens = ABSOLUTE.findall(old)
        if not tokens:
            raise Mismatch(f"{where}: {old!r} became {new!r} (no path in it)")
        pattern = "(.+?)".join(re.escape(p) for p in pieces)
        m = re.fullmatch(pattern, new, re.S)
        if m is None:
            raise Mismatch(f"{where}: {old!r} became {new!r}: more than its paths changed")
        self.strings += 1
        for token, got in zip(tokens, m.groups()):
            self._path(token, got, folder, where)

    def _path(self, old: str, new: str, folder: Path, where: str) -> None:
        self.paths += 1
        if ABSOLUTE.search(new) or Path(new).is_absolute() or PurePosixPath(new).is_absolute():
            raise Mismatch(f"{where}: {old} became {new}, an absolute path")
        old_parts = PurePosixPath(old.replace("\\", "/")).parts[1:]  # without the root
        new_parts = PurePosixPath(new).parts
        if new_parts and new_parts[0] in PLACEHOLDERS:
            target, parts = new_parts[0], new_parts[1:]
            resolved = None
        else:
            resolved = Path(os.path.normpath(folder / new))
            try:
                parts = resolved.relative_to(self.root).parts
            except ValueError:
                raise Mismatch(f"{where}: {old} became {new}, outside the tree") from None
            target = ""
        k = 0  # the common tail; the original keeps at least one component of its prefix
        while k < min(len(old_parts) - 1, len(parts)) and old_parts[-1 - k] == parts[-1 - k]:
            k += 1
        prefix = "/".join(old_parts[: len(old_parts) - k])
        replaced = target or "/".join(parts[: len(parts) - k])
        if target and k != len(parts):
            raise Mismatch(f"{where}: {old} became {new}: the placeholder's tail is not the path's")
        if prefix in self.seen and self.seen[prefix][0] != replaced:
            other, first = self.seen[prefix]
            raise Mismatch(f"{where}: prefix /{prefix} became {replaced}, elsewhere {other} ({first})")
        self.seen.setdefault(prefix, (replaced, where))
        if resolved is not None and not resolved.exists() and resolved.name != "tb":
            raise Mismatch(f"{where}: {old} became {new}, which names nothing ({resolved})")

    def value(self, old: Any, new: Any, folder: Path, where: str) -> None:
        if isinstance(old, dict) and isinstance(new, dict):
            if len(old) != len(new):
                raise Mismatch(f"{where}: {len(old)} keys became {len(new)}")
            for (ko, vo), (kn, vn) in zip(old.items(), new.items()):
                self.string(ko, kn, folder, f"{where}.{ko}")
                self.value(vo, vn, folder, f"{where}.{ko}")
        elif isinstance(old, list) and isinstance(new, list):
            if len(old) != len(new):
                raise Mismatch(f"{where}: {len(old)} items became {len(new)}")
            for i, (a, b) in enumerate(zip(old, new)):
                self.value(a, b, folder, f"{where}[{i}]")
        elif isinstance(old, str) and isinstance(new, str):
            self.string(old, new, folder, where)
        elif type(old) is not type(new):
            raise Mismatch(f"{where}: {old!r} became {new!r}")
        elif isinstance(old, float) and math.isnan(old):
            if not math.isnan(new):
                raise Mismatch(f"{where}: NaN became {new!r}")
        elif old != new:
            raise Mismatch(f"{where}: {old!r} became {new!r}")

    def lines(self, old: str, new: str, folder: Path, where: str, parse: Any = None) -> None:
        a, b = old.splitlines(keepends=True), new.splitlines(keepends=True)
        if len(a) != len(b):
            raise Mismatch(f"{where}: {len(a)} lines became {len(b)}")
        for i, (x, y) in enumerate(zip(a, b), 1):
            if parse is None:
                self.string(x, y, folder, f"{where}:{i}")
            elif x.strip() or y.strip():
                self.value(parse(x), parse(y), folder, f"{where}:{i}")

    def file(self, kind: str, old: bytes, new: bytes, folder: Path, where: str) -> None:
        if kind == ".zip":
            self._zip(old, new, folder, where)
            return
        a, b = _texts(kind, old)[""], _texts(kind, new)[""]
        if kind == ".json":
            self.value(json.loads(a), json.loads(b), folder, where)
        elif kind in (".jsonl", ".jsonl.gz"):
            self.lines(a, b, folder, where, json.loads)
        elif kind == ".csv":
            rows_a, rows_b = list(csv.reader(io.StringIO(a))), list(csv.reader(io.StringIO(b)))
            self.value(rows_a, rows_b, folder, where)
        else:
            self.lines(a, b, folder, where)

    def _zip(self, old: bytes, new: bytes, folder: Path, where: str) -> None:
        with zipfile.ZipFile(io.BytesIO(old)) as za, zipfile.ZipFile(io.BytesIO(new)) as zb:
            ia, ib = za.infolist(), zb.infolist()
            if [i.filename for i in ia] != [i.filename for i in ib]:
                raise Mismatch(f"{where}: members {[i.filename for i in ia]} became {[i.filename for i in ib]}")
            for x, y in zip(ia, ib):
                meta_x = (x.date_time, x.compress_type, x.external_attr, x.create_system)
                meta_y = (y.date_time, y.compress_type, y.external_attr, y.create_system)
                if meta_x != meta_y:
                    raise Mismatch(f"{where}!{x.filename}: metadata {meta_x} became {meta_y}")
                if x.filename == SB3_DATA:
                    da, db = json.loads(za.read(x)), json.loads(zb.read(y))
                    self.value(da, db, folder, f"{where}!{SB3_DATA}")
                elif za.read(x) != zb.read(y):
                    raise Mismatch(f"{where}!{x.filename}: its bytes changed")


def _original(against: str, root: Path, path: Path) -> bytes | None:
    rel = path.relative_to(root).as_posix()
    folder = Path(against)
    if folder.is_dir():
        source = folder / rel
        return source.read_bytes() if source.is_file() else None
    res = subprocess.run(["git", "-C", str(root), "show", f"{against}:{rel}"], capture_output=True)
    return res.stdout if res.returncode == 0 else None


def check(root: Path, files: list[Path], against: str = "HEAD") -> dict[str, Any]:
    """Every file of ``files`` that differs from its original in ``against`` (a git revision or a
    folder of the same layout) compared with it; the absolute paths left in any of them."""
    checker = Checker(root)
    changed, errors = [], []
    for path in files:
        old = _original(against, root, path)
        new = path.read_bytes()
        if old is None or old == new:
            continue
        rel = path.relative_to(root).as_posix()
        changed.append(rel)
        try:
            checker.file(_kind(path), old, new, path.parent, rel)
        except (Mismatch, ValueError, zipfile.BadZipFile, UnicodeDecodeError) as exc:
            errors.append(str(exc))
    return {
        "changed": changed,
        "errors": errors,
        "left": absolute_paths(root, files),
        "prefixes": checker.seen,
        "strings": checker.strings,
        "paths": checker.paths,
    }


# ----------------------------------------------------------------------------- command line
def _map_arg(text: str) -> Prefix:
    prefix, eq, target = text.partition("=")
    if not eq or not _is_absolute(prefix.rstrip("/") + "/x"):
        raise argparse.ArgumentTypeError(f"PREFIX=FOLDER with an absolute PREFIX, not {text!r}")
    return Prefix(re.escape(prefix.rstrip("/").removeprefix("/")), target.rstrip("/"), "--map")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("files", nargs="*", type=Path, help="files to rewrite or check (default: the records under docs/)")
    ap.add_argument("--root", type=Path, default=ROOT, help="the repository (or a tree of the same layout)")
    ap.add_argument("--check", action="store_true", help="compare the files with their originals, write nothing")
    ap.add_argument("--against", default="HEAD", help="--check's originals: a git revision or a folder")
    ap.add_argument(
        "--map",
        type=_map_arg,
        action="append",
        default=[],
        metavar="PREFIX=FOLDER",
        help="one more prefix: a folder relative to --root, or a placeholder",
    )
    ap.add_argument("--dry-run", action="store_true", help="say what would be rewritten, write nothing")
    args = ap.parse_args(argv)
    root = args.root.resolve()
    files = [p.resolve() for p in args.files] if args.files else candidate_files(root)
    if args.check:
        res = check(root, files, args.against)
        for prefix, (replaced, where) in sorted(res["prefixes"].items()):
            print(f"/{prefix} -> {replaced}   (first in {where})")
        print(
            f"{len(res['changed'])} files differ from {args.against}; {res['strings']} strings, {res['paths']} paths "
            f"changed, under {len(res['prefixes'])} prefixes"
        )
        for line in res["errors"] + [f"absolute path left: {x}" for x in res["left"]]:
            print(line, file=sys.stderr)
        return 1 if res["errors"] or res["left"] else 0
    try:
        res = rewrite(root, files, args.map, dry_run=args.dry_run)
    except ValueError as exc:
        print(exc, file=sys.stderr)
        return 2
    for p in res["prefixes"]:
        n = res["used"].get((p.pattern, p.target), 0)
        if n:
            print(f"{p.label} -> {p.target}: {n} paths   ({p.how})")
    print(f"{len(res['rewritten'])} files {'to rewrite' if args.dry_run else 'rewritten'}")
    for line in [f"names nothing: {x}" for x in res["missing"]] + [f"absolute path left: {x}" for x in res["left"]]:
        print(line, file=sys.stderr)
    return 1 if res["missing"] or res["left"] else 0


if __name__ == "__main__":
    sys.exit(main())

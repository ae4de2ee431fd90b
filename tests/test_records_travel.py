"""The committed files mean the same in every clone: none of them holds an absolute path of the
machine it was made on, and ``benchmarks/relative_records.py`` (which rewrote the records that did)
changes nothing but those paths: the numbers stay, the model zips load and act as before.

The absolute paths in this file are built at run time, so that it passes its own check.
"""

from __future__ import annotations

import gzip
import importlib.util
import io
import json
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
#: Files that are images or documents, never text.
BINARY = (".png", ".gif", ".pdf", ".jpg", ".jpeg", ".ico", ".svg")
#: A path of a user's machine: a POSIX path under a work, scratch, root or home folder, or a path on a
#: Windows drive (backslashes, escaped ones in JSON or Python, or slashes).  It must start a token,
#: so that ``m/s``, ``km/h`` or the path of a URL (``https://host/home/x``) are not taken for one.
ABSOLUTE = re.compile(r"(?<![\w.~/\\-])(?:/(?:work|tmp|root|home|Users)/|[A-Z]:(?:\\{1,2}|/)(?=\w))")
ROOTS = ("work", "tmp", "root", "home", "Users")


def _script():
    """``benchmarks/relative_records.py`` as a module (registered: its dataclasses look their module up)."""
    if "relative_records" in sys.modules:
        return sys.modules["relative_records"]
    spec = importlib.util.spec_from_file_location("relative_records", ROOT / "benchmarks" / "relative_records.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["relative_records"] = module
    spec.loader.exec_module(module)
    return module


def _text(blob: bytes) -> str | None:
    """``blob`` as text, or ``None`` when it is binary (a NUL byte, or not UTF-8)."""
    if b"\0" in blob:
        return None
    try:
        return blob.decode("utf-8")
    except UnicodeDecodeError:
        return None


def _texts(path: Path) -> list[tuple[str, str]]:
    """``(where, text)`` of a tracked file: its text, a gzipped file's, each text member of a zip."""
    blob = path.read_bytes()
    if path.suffix == ".zip":
        with zipfile.ZipFile(io.BytesIO(blob)) as zf:
            members = [(f"{path}!{i.filename}", _text(zf.read(i))) for i in zf.infolist() if not i.is_dir()]
        return [(w, t) for w, t in members if t is not None]
    if path.suffix == ".gz":
        blob = gzip.decompress(blob)
    text = _text(blob)
    return [] if text is None else [(str(path), text)]


def test_the_detector_flags_machine_paths_not_prose():
    flagged = [f"/{r}/x/model.zip" for r in ROOTS]
    flagged += [f'"out": "/{ROOTS[0]}/exp/out"', f"ppo:/{ROOTS[1]}/a+shield", f"replay:path=/{ROOTS[1]}/us101:pair=0"]
    flagged += ["C:" + "\\Users\\me", '"D:' + '\\\\data"', "E:" + "/data/x"]
    for text in flagged:
        assert ABSOLUTE.search(text), text
    prose = ["a in m/s and km/h", "https://example.org/home/x", "docs/tmp/x", f"`/{ROOTS[1]}`", "ppo:../runs/x"]
    prose += ["key:\\n", "<tmp>", "us101", f"file:///{ROOTS[1]}/x", "runs/ppo/uniform/seed0/tb"]
    for text in prose:
        assert not ABSOLUTE.search(text), text
    script = _script().ABSOLUTE  # the rewrite script's --check finds the same paths
    assert all(script.search(t) for t in flagged) and not any(script.search(t) for t in prose)


def test_no_tracked_file_holds_an_absolute_path():
    """Every tracked text file, gzipped file and text member of a zip (a model's ``data``, its
    ``dfmpc.json``), images and binary members left out."""
    try:
        out = subprocess.run(["git", "-C", str(ROOT), "ls-files", "-z"], check=True, capture_output=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    found = []
    checked = 0
    for name in out.decode().split("\0"):
        path = ROOT / name
        if not name or name.lower().endswith(BINARY) or not path.is_file():
            continue
        for where, text in _texts(path):
            checked += 1
            for m in ABSOLUTE.finditer(text):
                line = text[: m.start()].count("\n") + 1
                found.append(f"{Path(where).relative_to(ROOT)}:{line}: {text[m.start() : m.start() + 80]!r}")
    assert checked > 500
    assert not found, "\n".join(found[:50]) + (f"\n... {len(found)} in all" if len(found) > 50 else "")


RECORD = "docs/shields/agents-100/ppo-seed0-541fddf/run.json"  # names one committed agent, 5 ways
GRID = "docs/experiments/shielded-rl-100k"
RUN = f"{GRID}/runs/ppo-shield-beta/uniform/seed0"


def _as_the_machine_wrote_them(tmp_path: Path, with_run_json: bool) -> tuple[Path, str]:
    """A tree with the committed record and model as a machine that trained in ``machine`` wrote
    them (its absolute paths where they now hold relative ones); ``(tree, machine)``."""
    machine = f"/{ROOTS[3]}/someone/rl100k-{tmp_path.name}/out"  # never created: a path the records name
    machine_run = f"{machine}/runs/ppo-shield-beta/uniform/seed0"
    tree = tmp_path / "orig"
    relative = "../../../experiments/shielded-rl-100k/"
    record = (ROOT / RECORD).read_text()
    assert record.count(relative) == 9 and str(tmp_path) not in record
    (tree / RECORD).parent.mkdir(parents=True)
    (tree / RECORD).write_text(record.replace(relative, f"{machine}/"))
    (tree / RUN).mkdir(parents=True)
    with zipfile.ZipFile(ROOT / RUN / "model.zip") as src, zipfile.ZipFile(tree / RUN / "model.zip", "w") as dst:
        for info in src.infolist():
            body = src.read(info)
            if info.filename == "data":
                line = b'"tensorboard_log": "tb"'
                assert body.count(line) == 1
                body = body.replace(line, f'"tensorboard_log": "{machine_run}/tb"'.encode())
            dst.writestr(info, body)
    if with_run_json:  # the run's own record: the script reads the prefix from it
        run = json.loads((ROOT / RUN / "run.json").read_text())
        assert run["out"] == "."
        (tree / RUN / "run.json").write_text(json.dumps({**run, "out": machine_run}))
    return tree, machine


@pytest.mark.parametrize("how", ["derived", "map"])
def test_the_rewrite_changes_only_the_paths(tmp_path, how):
    """The prefix read from the run's ``run.json`` (``derived``) or given (``--map``): afterwards no
    absolute path is left, ``--check`` passes, the record is the committed one again, every number
    equal, and the model zip is the committed one but for ``tensorboard_log``."""
    rr = _script()
    orig, machine = _as_the_machine_wrote_them(tmp_path, with_run_json=how == "derived")
    work = tmp_path / "work"
    shutil.copytree(orig, work)
    mapped = [] if how == "derived" else ["--map", f"{machine}={GRID}"]
    assert rr.main(["--root", str(work), *mapped]) == 0
    files = rr.candidate_files(work)
    assert len(files) == 2 + (how == "derived")
    assert rr.absolute_paths(work, files) == []
    for path in files:
        assert all(machine not in text for text in rr._texts(rr._kind(path), path.read_bytes()).values())
    assert rr.main(["--root", str(work), "--check", "--against", str(orig)]) == 0

    new, old = json.loads((work / RECORD).read_text()), json.loads((orig / RECORD).read_text())
    assert (work / RECORD).read_text() == (ROOT / RECORD).read_text()  # back to the committed record
    for key in ("episodes", "seed", "scenario_sha256", "steps", "random_start", "commit", "drivers"):
        assert new[key] == old[key]
    assert list(new["shield_modes"].values()) == list(old["shield_modes"].values())
    assert all(c.startswith("ppo:../../../experiments/shielded-rl-100k/runs/") for c in new["controllers"])

    with zipfile.ZipFile(work / RUN / "model.zip") as a, zipfile.ZipFile(orig / RUN / "model.zip") as b:
        assert a.namelist() == b.namelist()
        for info in a.infolist():
            if info.filename != "data":
                assert a.read(info) == b.read(info.filename), info.filename
        data_new, data_old = json.loads(a.read("data")), json.loads(b.read("data"))
    assert data_new["tensorboard_log"] == "tb" and data_old["tensorboard_log"].startswith(machine)
    assert {k: v for k, v in data_new.items() if k != "tensorboard_log"} == {
        k: v for k, v in data_old.items() if k != "tensorboard_log"
    }
    with zipfile.ZipFile(work / RUN / "model.zip") as a, zipfile.ZipFile(ROOT / RUN / "model.zip") as c:
        assert all(a.read(i) == c.read(i.filename) for i in a.infolist())  # the committed zip's members

    # a number changed with the paths is refused
    tampered = (work / RECORD).read_text().replace('"episodes": 100', '"episodes": 101')
    (work / RECORD).write_text(tampered)
    assert rr.main(["--root", str(work), "--check", "--against", str(orig)]) == 1


def test_the_rewritten_model_loads_and_acts_as_the_committed_one(tmp_path):
    pytest.importorskip("stable_baselines3")
    from dfmpc.agents.saved import load_agent
    from stable_baselines3 import PPO

    rr = _script()
    orig, machine = _as_the_machine_wrote_them(tmp_path, with_run_json=False)
    assert rr.main(["--root", str(orig), "--map", f"{machine}={GRID}"]) == 0
    rewritten, committed = orig / RUN / "model.zip", ROOT / RUN / "model.zip"
    a, b = PPO.load(str(rewritten), device="cpu"), PPO.load(str(committed), device="cpu")
    assert a.tensorboard_log == "tb"
    space = a.observation_space
    space.seed(3)
    obs = np.stack([space.sample() for _ in range(8)])
    assert np.array_equal(a.predict(obs, deterministic=True)[0], b.predict(obs, deterministic=True)[0])
    agent, reference = load_agent(rewritten, algo="ppo"), load_agent(committed, algo="ppo")
    assert np.array_equal(agent.observation_scale, reference.observation_scale)
    raw = obs * agent.observation_scale
    assert np.array_equal(agent.predict(raw)[0], reference.predict(raw)[0])

"""Nothing lost, nothing mixed: output folders, resumes and interrupted commands."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from dfmpc.core.errors import ValidationError
from dfmpc.core.files import out_dir

from dfmpc.cli import main


def test_a_folder_with_results_is_refused_without_resume_or_overwrite(tmp_path):
    out = tmp_path / "results"
    out_dir(out)
    (out / "episodes.jsonl").write_text("{}\n")
    with pytest.raises(ValidationError, match="--out: expected an empty or new folder.*--resume.*--overwrite"):
        out_dir(out)
    assert out_dir(out, resume=True) == out and out_dir(out, overwrite=True) == out
    assert (out / "episodes.jsonl").read_text() == "{}\n"  # neither option deletes by itself
    # every command says so before it starts
    for argv in (
        ["evaluate", "--controllers", "brake", "--drivers", "uniform", "--episodes", "1"],
        ["soak", "--episodes", "1"],
        ["reproduce"],
        ["bench", "--quick", "--include", "memory"],
        ["train", "--algo", "ppo", "--timesteps", "8"],
        ["experiment", "tiny"],
        ["calibrate", "--driver", "idm"],
    ):
        assert main([*argv, "--out", str(out)]) == 2, argv
    assert (out / "episodes.jsonl").read_text() == "{}\n"


#: A cheap evaluation: the braking policy on the uniform driver, episodes of 3 steps.
BRAKE_ON_UNIFORM = ("evaluate", "--controllers", "brake", "--drivers", "uniform", "--episode-steps", "3")


def test_evaluate_into_a_non_empty_folder_keeps_or_replaces_its_episodes(tmp_path):
    args = [*BRAKE_ON_UNIFORM, "--out", str(tmp_path / "e")]
    assert main([*args, "--episodes", "3"]) == 0
    lines = (tmp_path / "e" / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 3
    assert main([*args, "--episodes", "1"]) == 2  # refused: the 3 episodes stay
    assert (tmp_path / "e" / "episodes.jsonl").read_text().splitlines() == lines
    assert main([*args, "--episodes", "4", "--resume"]) == 0
    assert len((tmp_path / "e" / "episodes.jsonl").read_text().splitlines()) == 4
    assert main([*args, "--episodes", "1", "--overwrite"]) == 0
    assert len((tmp_path / "e" / "episodes.jsonl").read_text().splitlines()) == 1


def test_a_resume_with_another_scenario_content_is_refused(tmp_path):
    """The check compares the scenario's content, not its path: the same file, edited, is refused."""
    import yaml
    from dfmpc.core.config import to_mapping
    from dfmpc.core.scenario import scenario_config

    path = tmp_path / "mine.yaml"
    data = to_mapping(scenario_config("paper"))
    path.write_text(yaml.safe_dump(data))
    args = [*BRAKE_ON_UNIFORM, "--scenario", str(path)]
    out = ["--out", str(tmp_path / "e")]
    assert main([*args, "--episodes", "1", *out]) == 0
    run = json.loads((tmp_path / "e" / "run.json").read_text())
    assert len(run["scenario_sha256"]) == 64
    data["platoon"]["tau"] = 2.0
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ValidationError, match="--resume: scenario_sha256"):
        from dfmpc.experiments.evaluate import evaluate

        evaluate(["brake"], ["uniform"], 2, 0, tmp_path / "e", resume=True, scenario=str(path), steps=3, progress=False)


@pytest.mark.slow
def test_ctrl_c_in_train_checkpoints_exits_130_and_says_how_to_resume(tmp_path):
    """A real SIGINT to ``dfmpc train``: exit status 130, a resumable checkpoint, the resume command
    printed; ``--resume`` then continues from it.  ``--resume`` without a checkpoint says so."""
    out = tmp_path / "run"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "dfmpc.cli", "train", "--algo", "sac", "--no-shield", "--timesteps", "100000"]
    proc = subprocess.Popen(
        [*cmd, "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env
    )
    deadline = time.time() + 300  # generous: on a loaded machine the child can be starved for minutes
    while time.time() < deadline and not (out / "episodes.csv").exists():
        time.sleep(0.5)
    time.sleep(3.0)  # some training steps
    proc.send_signal(signal.SIGINT)
    text, _ = proc.communicate(timeout=300)
    assert proc.returncode == 130, text
    assert "--resume" in text and "checkpoint written" in text
    state = json.loads((out / "checkpoints" / "state.json").read_text())
    assert state["timesteps"] > 0
    fresh = tmp_path / "fresh"
    res = subprocess.run(
        [*cmd[:-2], "--timesteps", "64", "--out", str(fresh), "--resume"], capture_output=True, text=True, env=env
    )
    assert res.returncode == 0 and "holds no checkpoint" in res.stdout


@pytest.mark.slow
def test_pool_workers_end_when_their_parent_is_killed(tmp_path):
    """SIGKILL of an evaluation with --jobs 2: its worker processes end within seconds."""
    script = tmp_path / "run.py"
    script.write_text(
        "import sys\nfrom dfmpc.cli import main\nif __name__ == '__main__':\n    sys.exit(main(sys.argv[1:]))\n"
    )
    out = tmp_path / "e"
    args = ["evaluate", "--controllers", "dfmpc", "--drivers", "uniform", "--episodes", "40", "--jobs", "2"]
    proc = subprocess.Popen(
        [sys.executable, str(script), *args, "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    deadline = time.time() + 120
    children: list[int] = []
    while time.time() < deadline and len(children) < 2:
        time.sleep(0.5)
        children = _children(proc.pid)
    assert len(children) >= 2
    proc.kill()
    proc.wait()
    time.sleep(4.0)
    alive = [pid for pid in children if _alive(pid)]
    assert alive == []


def _children(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True).stdout
    return [int(p) for p in out.split()]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    stat = subprocess.run(["ps", "-o", "stat=", "-p", str(pid)], capture_output=True, text=True).stdout.strip()
    return bool(stat) and not stat.startswith("Z")


def test_check_solves_from_the_initial_state_and_evaluate_refuses_before_writing(tmp_path, capsys):
    """A 12 m gap between the humans: every assumption holds, but the OCP has no solution at k = 0.
    ``dfmpc check`` says so and exits 1 (it said "All assumptions hold" and 0); ``evaluate`` refuses
    before it creates --out.  The paper scenario passes, also with --json."""
    import yaml
    from dfmpc.core.config import replace_path, to_mapping
    from dfmpc.core.scenario import scenario_config

    path = tmp_path / "gap12.yaml"
    path.write_text(yaml.safe_dump(to_mapping(replace_path(scenario_config("paper"), "platoon.driving.gap", 12.0))))
    assert main(["check", "--scenario", str(path)]) == 1
    text = capsys.readouterr().out
    assert "All assumptions hold" in text and "no solution from this initial state" in text
    assert main(["check", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["first_step"]["feasible"] and report["first_step"]["u0"][0] > 2.7 and report["passes"]
    out = tmp_path / "never"
    args = ["evaluate", "--controllers", "brake", "--drivers", "uniform", "--episodes", "1", "--scenario", str(path)]
    assert main([*args, "--out", str(out)]) == 2
    assert "k = 0" in capsys.readouterr().err and not out.exists()


def test_scenario_options_of_train_and_video_and_paths_relative_to_the_training_yaml(tmp_path):
    import yaml
    from dfmpc.agents.train import load_train_config
    from dfmpc.core.config import to_mapping
    from dfmpc.core.scenario import scenario_config

    folder = tmp_path / "cfg"
    folder.mkdir()
    (folder / "mine.yaml").write_text(yaml.safe_dump(to_mapping(scenario_config("paper"))))
    train_yaml = folder / "train.yaml"
    data = yaml.safe_load(open(__import__("dfmpc.agents.train", fromlist=["x"]).default_config_path("ppo")))
    data["env"]["scenario"] = "mine.yaml"  # relative to the YAML, not to the current folder
    train_yaml.write_text(yaml.safe_dump(data))
    cfg = load_train_config("ppo", str(train_yaml))
    assert cfg.env.scenario == str(folder / "mine.yaml")
    assert load_train_config("ppo", str(train_yaml), scenario="paper").env.scenario == "paper"
    with pytest.raises(Exception, match="scenario"):
        load_train_config("ppo", scenario="no-such-scenario")
    out = tmp_path / "v"
    args = ["video", "--controller", "brake", "--driver", "uniform", "--episode-steps", "2", "--out", str(out)]
    assert main([*args, "--scenario", str(folder / "mine.yaml")]) == 0
    assert (out / "brake-uniform-seed0.gif").is_file()
    assert main(args) == 2  # the file exists now
    assert main(["video", "--controller", "lqr", "--out", str(tmp_path / "x")]) == 2


def test_evaluate_log_lines_name_their_episode_and_quiet_silences_them(tmp_path, capsys):
    """Solver warnings come through the progress bar with controller, driver and episode (every solve
    made to fail: the first step warns of its retries and of the emergency input)."""
    import dfmpc.controllers.dfmpc as dfm
    from dfmpc.experiments.evaluate import evaluate

    real = dfm.DFMPC.__init__

    def faulty(self, *a, **kw):
        kw.setdefault("fault_rate", 1.0)  # every solve fails: the first step retries and warns
        real(self, *a, **kw)

    try:
        dfm.DFMPC.__init__ = faulty  # type: ignore[method-assign]
        evaluate(["dfmpc"], ["uniform"], 1, 0, tmp_path / "a", steps=6, progress=False)
        loud = capsys.readouterr()
        evaluate(["dfmpc"], ["uniform"], 1, 0, tmp_path / "b", steps=6, progress=False, quiet=True)
        quiet = capsys.readouterr()
    finally:
        dfm.DFMPC.__init__ = real  # type: ignore[method-assign]
    lines = [ln for ln in (loud.out + loud.err).splitlines() if "episode 0:" in ln]
    assert lines and all(ln.startswith("dfmpc | uniform | episode 0: k=") for ln in lines)
    assert "episode 0:" not in quiet.out + quiet.err


def test_small_front_door_errors_say_the_right_thing(tmp_path, capsys):
    """A model file that is not a zip is a clear error (it was a BadZipFile traceback); the video's
    errors name --controller (they named --controllers); --no-shield's help shows no default."""
    from dfmpc.experiments.evaluate import parse_controller

    fake = tmp_path / "model.zip"
    fake.write_text("not a zip")
    with pytest.raises(ValidationError, match=r"--controllers: expected an SB3 model zip file.*not a zip"):
        parse_controller(f"ppo:{fake}")
    assert main(["video", "--controller", "lqr", "--out", str(tmp_path / "x")]) == 2
    assert "--controller:" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = capsys.readouterr().out
    line = next(ln for ln in text.splitlines() if "--no-shield" in ln and "without" in ln)
    assert "default" not in line


def test_progress_in_a_log_is_lines_not_carriage_returns(tmp_path):
    """With stderr redirected (a log file, a pipe) the progress is a plain line at every tenth of the
    work: tqdm's carriage returns would pile up in one unreadable line."""
    import contextlib
    import io

    from dfmpc.experiments.backends import LineProgress

    bar = LineProgress(20, "episodes", "ep")
    with contextlib.redirect_stderr(io.StringIO()) as err:
        for _ in range(20):
            bar.update(1)
        bar.close()
    lines = err.getvalue().splitlines()
    assert len(lines) == 10 and lines[0].startswith("episodes: 2/20 ep (10 %)") and "20/20 ep (100 %)" in lines[-1]
    run = subprocess.run(
        [sys.executable, "-m", "dfmpc.cli", "soak", "--episodes", "2", "--out", str(tmp_path / "s")],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 0, run.stderr
    assert "\r" not in run.stderr and "soak: 2/2 ep (100 %)" in run.stderr


def test_the_printed_table_is_short_and_results_md_has_every_column(tmp_path):
    from dfmpc.experiments.evaluate import SHORT_COLUMNS, evaluate, results_markdown

    rows = evaluate(["brake"], ["idm"], 2, 0, tmp_path / "e", steps=3, progress=False)
    short = results_markdown(rows, short=True).splitlines()
    assert short[0].startswith("Rates are shares") and short[1] == ""
    assert short[2].count("|") == len(SHORT_COLUMNS) + 1 and "Notes:" not in "\n".join(short)
    full = (tmp_path / "e" / "results.md").read_text()
    assert "Notes:" in full and "candidate feasible" in full  # brake on idm: identical episodes


def test_results_md_starts_with_its_legend_labels_rates_and_says_why_a_reference_is_missing(tmp_path):
    """The first line defines the columns, every rate's head says what it is a share of, and a missing
    clairvoyant ratio says why: not evaluated (uniform), or not applicable (idm, a reactive driver)."""
    from dfmpc.experiments.evaluate import evaluate
    from dfmpc.experiments.results import COLUMNS

    evaluate(["brake"], ["uniform"], 1, 0, tmp_path / "a", steps=3, progress=False)
    evaluate(["brake", "clairvoyant"], ["uniform", "idm"], 1, 0, tmp_path / "b", steps=3, progress=False)
    alone, both = ((tmp_path / d / "results.md").read_text().splitlines() for d in "ab")
    for lines in (alone, both):
        assert lines[0].startswith("Rates are shares of all steps (steps) or of all episodes (episodes)")
        for word in ("violation", "assumption failure", "fallback", "intervention", "stage cost"):
            assert word in lines[0]
        head = [h.strip() for h in lines[2].strip("|").split("|")]
        assert head == [h for _, h in COLUMNS]
        assert all(h.endswith(("(steps)", "(steps) [95% CI]", "(episodes) [95% CI]")) for h in head if "rate" in h)
    assert "- stage cost / clairvoyant's on uniform: n/a, clairvoyant was not evaluated on it" in "\n".join(alone)
    text = "\n".join(both)
    assert "- stage cost / clairvoyant's on idm: n/a, the clairvoyant MPC is not applicable" in text
    assert "on uniform: n/a" not in text  # there the ratio is given


def test_one_formatter_makes_every_table_cell():
    """experiments/cells.py decides what a missing value, a flag, a number, a percentage and an interval
    look like; the tables of evaluate, experiment and benchmarks/ only name their format."""
    from fractions import Fraction

    from dfmpc.experiments.cells import cell

    assert cell(float("nan")) == "n/a" and cell(None, ".2f", missing="-") == "-"
    assert (cell(True), cell(False)) == ("yes", "no")
    assert (cell(30000), cell(30000.0), cell("ppo")) == ("30000", "3e+04", "ppo")  # an integer as it is
    assert cell(0.0123, ".2f", percent=True, low=0.01, high=0.015) == "1.23 % [1.00, 1.50]"
    assert cell(0.5, ".4f", low=0.25, high=0.75) == "0.5000 [0.2500, 0.7500]"
    assert cell(1.5, ".3g", low=float("nan"), high=float("nan")) == "1.5"  # no interval from one seed
    # a share of counts is rounded once, as 100 * count / total: 83.85 % is a tie below 83.85
    assert cell(Fraction(5031, 6000), ".1f", percent=True) == f"{100 * 5031 / 6000:.1f} %" == "83.8 %"
    assert cell(5031 / 6000, ".1f", percent=True) == "83.9 %"  # the float share, rounded twice

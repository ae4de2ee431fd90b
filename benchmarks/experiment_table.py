"""The README's RL table from experiment folders (``dfmpc experiment ... --out DIR``).

``python benchmarks/experiment_table.py DIR [DIR ...]`` prints it; ``--readme FILE`` writes it between
the ``<!-- rl:begin -->`` / ``<!-- rl:end -->`` markers.  Per variant (mean over seeds, evaluation
on the held-out seeds of the driver ``--driver``, with the seeds' range): the violation rate in
training, without the shield, behind it (with its intervention rate, in the evaluation's shield mode),
the stage cost against the DFMPC's, and the share of the clairvoyant MPC's advantage over the DFMPC
that the agent captures.  Several folders make one table when their evaluations are the same
(episodes, seed, starts and shield mode; else ``ValueError``): each folder's variants against its own
references."""

from __future__ import annotations

import argparse
import csv
import json
import re
from pathlib import Path

from dfmpc.core.files import print_or_replace_block
from dfmpc.experiments.cells import cell


def _pct_digits(values: list[float]) -> int:
    """1 decimal of a percentage, 2 where a non-zero value would round to 0.0 %."""
    return 2 if any(0 < abs(v) < 0.0005 for v in values) else 1


def _f(v: float | None, pct: bool = False, digits: int | None = None) -> str:
    """``v`` with ``digits`` decimals (default: 2, or :func:`_pct_digits` of a percentage); ``-`` for none."""
    d = (_pct_digits([v]) if pct and v is not None else 2) if digits is None else digits
    return cell(v, f".{d}f", percent=pct, missing="-")


def _spread(values: list[float], pct: bool = False, digits: int | None = None) -> str:
    """The mean over seeds with the seeds' range: ``1.2 % [0.4, 2.0]``."""
    if not values:
        return "-"
    mean = sum(values) / len(values)
    if len(values) == 1 or min(values) == max(values):
        return _f(mean, pct, digits)
    d = (_pct_digits(values) if pct else 2) if digits is None else digits
    return cell(mean, f".{d}f", percent=pct, low=min(values), high=max(values), missing="-")


#: An agent of the evaluation: ``ALGO:../runs/VARIANT/DRIVER/seedK/model.zip[+shield...]`` (relative to
#: ``evaluation/``, as ``dfmpc experiment`` names it), or the absolute path of an older record.
_AGENT = re.compile(
    r"^\w+:(?:.*/)?runs/(?P<variant>[^/]+)/(?P<driver>[^/]+)/seed(?P<seed>\d+)/model\.zip(?P<shield>\+shield\S*)?$"
)


def per_seed(folder: Path, driver: str) -> dict[tuple[str, bool], list[dict]]:
    """The evaluation's rows of each (variant, behind the shield) on ``driver``, one per seed."""
    out: dict[tuple[str, bool], list[dict]] = {}
    for row in json.loads((folder / "evaluation" / "results.json").read_text()):
        m = _AGENT.search(row["controller"])
        if m and row["driver"] == driver and row.get("episodes"):
            out.setdefault((m["variant"], bool(m["shield"])), []).append(row)
    return out


def _reference(folder: Path, name: str, driver: str) -> float | None:
    for row in json.loads((folder / "evaluation" / "results.json").read_text()):
        if row["controller"] == name and row["driver"] == driver and row.get("episodes"):
            return float(row["mean_stage_cost"])
    return None


def _training(folder: Path, info: dict, variant: str) -> tuple[float | None, int]:
    """The violation rate over every training step of a variant's runs (their ``episodes.csv``) and the
    steps its least-trained seed reached (``experiment.json``)."""
    steps = violations = 0.0
    reached = []
    for seed in info["config"]["seeds"]:
        name = f"{variant}/{info['config']['drivers'][0]}/seed{seed}"
        path = folder / "runs" / name / "episodes.csv"
        rows = list(csv.DictReader(open(path))) if path.is_file() else []
        steps += sum(float(r["length"]) for r in rows)
        violations += sum(float(r["violations"]) for r in rows)
        reached.append(int(info["runs"].get(name, {}).get("timesteps", 0)))
    return (violations / steps if steps else None), min(reached, default=0)


def _rows(folder: Path, driver: str, gain_column: bool) -> list[str]:
    info = json.loads((folder / "experiment.json").read_text())
    cfg = info["config"]
    seeds = per_seed(folder, driver)
    dfmpc, clairvoyant = _reference(folder, "dfmpc", driver), _reference(folder, "clairvoyant", driver)
    lines = []
    for v in cfg["variants"]:
        off, on = seeds.get((v, False), []), seeds.get((v, True), [])
        shielded = (
            f"{_spread([r['violation_rate_steps'] for r in on], True)} / "
            f"{_spread([r['intervention_rate'] for r in on], True)}"
            if on
            else "-"
        )
        costs = [float(r["mean_stage_cost"]) for r in (on or off)]
        ratio = _spread([c / dfmpc for c in costs], digits=3) if dfmpc and costs else "-"
        gain = "-"
        if dfmpc and clairvoyant and on and dfmpc > clairvoyant:  # behind the shield: a safe agent's gain
            gain = _spread([(dfmpc - c) / (dfmpc - clairvoyant) for c in costs], True)
        train, reached = _training(folder, info, v)
        off_text = _spread([r["violation_rate_steps"] for r in off], True) if off else "-"
        evaluated = max(len(on), len(off))
        label = v if evaluated == len(cfg["seeds"]) else f"{v} ({evaluated} of {len(cfg['seeds'])} seeds)"
        tail = f" {gain} |" if gain_column else ""
        lines.append(f"| {label} | {reached} | {_f(train, True)} | {off_text} | {shielded} | {ratio} |{tail}")
    return lines


def _evaluation(cfg: dict) -> tuple:
    ev = cfg["evaluation"]
    return (ev["episodes"], ev.get("seed"), bool(ev.get("random_start")), ev.get("shield_mode", "certified"))


def table(folders: Path | list[Path], driver: str, gain: bool = True) -> str:
    """One table of the folders' variants; ``gain``: with the clairvoyant's-gain column."""
    folders = [folders] if isinstance(folders, Path) else list(folders)
    infos = [json.loads((f / "experiment.json").read_text()) for f in folders]
    cfg = infos[0]["config"]
    ev = cfg["evaluation"]
    for f, info in zip(folders[1:], infos[1:]):
        if _evaluation(info["config"]) != _evaluation(cfg):
            raise ValueError(
                f"{f}: evaluation (episodes, seed, random starts, shield mode) "
                f"{_evaluation(info['config'])}, expected {_evaluation(cfg)} as in {folders[0]}"
            )
    seeds = {tuple(i["config"]["seeds"]) for i in infos}
    each = len(seeds) > 1  # seeds named per experiment where they differ
    runs = "; ".join(
        f"`{i['config']['name']}` at `{i['commit']}`" + (f" (seeds {i['config']['seeds']})" if each else "")
        for i in infos
    )
    trained = sorted({d for i in infos for d in i["config"]["drivers"]})
    common = "" if each else f", seeds {cfg['seeds']}"
    gain_text = "; clairvoyant's gain = (DFMPC - agent) / (DFMPC - clairvoyant)" if gain else ""
    lines = [
        f"{runs}{common}: "
        f"trained on `{', '.join(trained)}`, evaluated on {ev['episodes']} held-out episodes of `{driver}`"
        f"{' from random starts' if ev.get('random_start') else ''}, with the {_evaluation(cfg)[3]} shield or none; "
        f"mean over seeds [range]; stage cost behind the shield if evaluated with it{gain_text}.",
        "",
        "| variant | steps | violations in training | violations, no shield | violations / interventions, shield "
        "| stage cost / DFMPC |" + (" clairvoyant's gain |" if gain else ""),
        "|---|---|---|---|---|---|" + ("---|" if gain else ""),
    ]
    for f in folders:
        lines += _rows(f, driver, gain)
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("folders", type=Path, nargs="+", help="experiment folders (one table)")
    ap.add_argument("--driver", default="uniform")
    ap.add_argument("--readme", type=Path)
    ap.add_argument("--no-gain", action="store_true", help="leave out the clairvoyant's-gain column")
    args = ap.parse_args()
    text = table(args.folders, args.driver, gain=not args.no_gain)
    print_or_replace_block(text, args.readme, "rl")


if __name__ == "__main__":
    main()

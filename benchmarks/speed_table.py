"""Print the README's Speed table from a ``bench.json`` (``dfmpc bench --out DIR``); with
``--readme FILE`` write it between the ``<!-- speed:begin -->`` / ``<!-- speed:end -->`` markers."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from dfmpc.core.files import print_or_replace_block
from dfmpc.experiments.cells import cell


def _k_row(by_k: dict[str, float]) -> str:
    items = sorted(((int(k), v) for k, v in by_k.items()))
    early = " ".join(f"{k}: {cell(v, '.0f')}" for k, v in items if k <= 5)
    late = [v for k, v in items if k > 5]
    tail = f"; k > 5 median {cell(sorted(late)[len(late) // 2], '.0f')}" if late else ""
    return early + tail


def _dfmpc_rows(bench: dict, short: bool) -> list[str]:
    """The DFMPC's step times and the straightforward formulation's next to them."""
    lines = []
    d = bench.get("dfmpc")
    if d:
        step = d["step"]
        times = " / ".join(cell(t, ".1f") for t in (step["p50_ms"], step["p95_ms"], d.get("mean_ms_all_steps")))
        lines.append(f"| DFMPC step p50 / p95 / mean over all steps [ms] | {times} |")
        lines.append(f"| DFMPC first step, cold [ms] | {cell(1e3 * d['first_step_s'], '.0f')} |")
        if "p50_ms_by_k" in d and not short:
            lines.append(f"| DFMPC p50 per k [ms] | {_k_row(d['p50_ms_by_k'])} |")
    r = bench.get("reference")
    if r:
        lines.append(
            f"| straightforward formulation (all rows dualized, cvxpy + PIQP) p50 [ms] | "
            f"{cell(r['solve']['p50_ms'], '.0f')} (agreement {cell(r['objective_rel_diff_max'], '.1e')} relative) |"
        )
    return lines


def _shield_rows(bench: dict, short: bool) -> list[str]:
    """The shields' steps per second (the README keeps random proposals from random starts and safe ones
    from the fixed start) and the certified shield's first step."""
    lines = []
    for sh in bench.get("shield", []) if isinstance(bench.get("shield"), list) else []:
        mode = sh.get("mode", "exact")
        if short and (not sh["fast_paths"] or (sh["proposals"] == "random") != sh["randomize_initial_state"]):
            continue
        name = (
            f"shield ({mode}), {sh['proposals']} proposals, "
            f"{'random' if sh['randomize_initial_state'] else 'fixed'} start"
            + ("" if sh["fast_paths"] else ", QP only")
        )
        per_k = "" if short else f" ({sh['steps']} steps; p50 per k: {_k_row(sh['p50_ms_by_k'])} ms)"
        lines.append(f"| {name} [steps/s] | **{cell(sh['steps_per_s'], '.1f')}**{per_k} |")
        if mode == "certified" and sh["proposals"] == "random" and sh["randomize_initial_state"] and "first_step" in sh:
            first = cell(sh["first_step"]["p50_ms"], ".1f")
            lines.append(f"| shield (certified), first step from a random start p50 [ms] | {first} |")
    return lines


def _conservatism_rows(bench: dict, short: bool) -> list[str]:
    """The certified shield's widths against the exact ones (the README keeps k > 0) and how often
    its input differs."""
    cons = bench.get("conservatism")
    if not cons:
        return []
    lines = []
    for group, label in (("k>0", "k > 0"), ("k0", "k = 0")):
        c = cons[group]
        ratios = " / ".join(cell(c[f"width_ratio_{q}"], ".4f") for q in ("p50", "p10", "min"))
        lines.append(f"| certified width / exact width, {label}: p50 / p10 / min | {ratios} ({c['states']} states) |")
        if short:
            break
    diff = [cons[g]["differs_share"] * cons[g]["states"] for g in ("k0", "k>0")]
    total = cons["k0"]["states"] + cons["k>0"]["states"]
    share = cell(sum(diff) / max(total, 1), ".1f", percent=True)
    lines.append(f"| steps where the certified input differs from the exact one by > 1e-3 m/s² | {share} |")
    return lines


def _ppo_rows(bench: dict, short: bool) -> list[str]:
    lines = []
    for row in (bench.get("ppo", []) or [])[: 1 if short else None]:
        # the steps the run trained (its summary): benches before 2026-12-17 asked for `timesteps` but
        # trained the training YAML's budget
        steps = int((row.get("summary") or {}).get("timesteps", row["timesteps"]))
        lines.append(
            f"| PPO {steps} steps behind the certified shield, {row['n_envs']} process(es) [min] | "
            f"{cell(row['seconds'] / 60, '.1f')} ({cell(steps / row['seconds'], '.0f')} steps/s) |"
        )
    return lines


def table(bench: dict, short: bool = False) -> str:
    """The table; ``short`` leaves out the per-k figures (the README's version)."""
    m = bench["machine"]
    lines = [
        f"Commit `{m.get('commit', '?')}`, {m.get('cpu', '?')}, {m.get('cpus', '?')} cores, Python {m.get('python')}, "
        f"PIQP {m.get('piqp')}, {'quick' if bench.get('quick') else 'full'} run, seed {bench.get('seed')}.",
        "",
        "| what | figure |",
        "|---|---|",
    ]
    for rows in (_dfmpc_rows, _shield_rows, _conservatism_rows, _ppo_rows):
        lines += rows(bench, short)
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("bench", type=Path)
    ap.add_argument("--readme", type=Path)
    ap.add_argument("--short", action="store_true", help="without the per-k figures")
    args = ap.parse_args()
    text = table(json.loads(args.bench.read_text()), short=args.short)
    print_or_replace_block(text, args.readme, "speed")


if __name__ == "__main__":
    main()

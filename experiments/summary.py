"""The summary of an experiment's evaluation: the names its trained agents are evaluated under, and
one row per (variant, training driver, shield at evaluation, evaluation driver), over seeds."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from .curves import read_episodes
from .experiment_config import ExperimentConfig, Run, train_config


def agent_controllers(cfg: ExperimentConfig, out: Path | None = None) -> dict[str, tuple[str, str, int, bool]]:
    """``dfmpc evaluate`` controller names of the trained agents -> (variant, driver, seed, shielded).

    A name holds the model's path relative to the evaluation's folder (``out/evaluation``), where the
    records that name it are: ``ppo:../runs/ppo/uniform/seed0/model.zip+shield``, the same in every
    copy of the folder (``out`` is not part of it)."""
    names: dict[str, tuple[str, str, int, bool]] = {}
    for variant, over in cfg.variants.items():
        trained_shielded = bool((over.get("shield") or {}).get("enabled", True))
        # a residual agent's base is the shield's candidate: without the shield it has no base input
        residual = train_config(cfg, Run(variant, cfg.drivers[0], cfg.seeds[0])).residual
        needs_shield = residual is not None and residual.base == "candidate"
        for driver in cfg.drivers:
            for s in cfg.seeds:
                path = (Run(variant, driver, s).folder(Path("..")) / "model.zip").as_posix()
                for shield in cfg.evaluation.shield:
                    if shield and not trained_shielded and not cfg.evaluation.shield_unshielded_agents:
                        continue
                    if needs_shield and not shield:
                        continue
                    mode = cfg.evaluation.shield_mode
                    suffix = ("+shield" if mode == "certified" else f"+shield:mode={mode}") if shield else ""
                    names[f"{over['algo']}:{path}{suffix}"] = (variant, driver, s, shield)
    return names


def summarize(
    cfg: ExperimentConfig, out: Path, eval_rows: list[dict[str, Any]], agents: dict[str, tuple[str, str, int, bool]]
) -> list[dict[str, Any]]:
    """One row per (variant, training driver, shield at evaluation, evaluation driver), over seeds."""
    by = {(r["controller"], r["driver"]): r for r in eval_rows}
    rows = []
    for variant in cfg.variants:
        for tdriver in cfg.drivers:
            train_eps = {s: read_episodes(Run(variant, tdriver, s).folder(out) / "episodes.csv") for s in cfg.seeds}
            steps = sum(e["length"] for eps in train_eps.values() for e in eps)
            viol = sum(e["violations"] for eps in train_eps.values() for e in eps)
            last = [e for s in cfg.seeds for e in train_eps[s] if e["timesteps"] > cfg.timesteps - cfg.curve_every]
            for shield in cfg.evaluation.shield:
                for edriver in cfg.evaluation.drivers:
                    found = [
                        by.get((name, edriver))
                        for name, (v, d, _s, sh) in agents.items()
                        if v == variant and d == tdriver and sh == shield
                    ]
                    cells: list[dict[str, Any]] = [c for c in found if c is not None and c.get("episodes")]
                    if not cells:
                        continue
                    ref = by.get(("dfmpc", edriver))

                    def avg(key: str, cells: list[dict[str, Any]] = cells) -> float:
                        vals = [float(c[key]) for c in cells if c.get(key) is not None]
                        vals = [v for v in vals if math.isfinite(v)]
                        return float(np.mean(vals)) if vals else float("nan")

                    cost = avg("mean_stage_cost")
                    ref_cost = float(ref["mean_stage_cost"]) if ref and ref.get("episodes") else float("nan")
                    rows.append(
                        {
                            "variant": variant,
                            "algo": cfg.variants[variant]["algo"],
                            "train_driver": tdriver,
                            "train_shield": bool((cfg.variants[variant].get("shield") or {}).get("enabled", True)),
                            "train_violation_rate": viol / steps if steps else float("nan"),
                            "train_last_bin_intervention_rate": float(np.mean([e["intervention_rate"] for e in last]))
                            if last
                            else float("nan"),
                            "eval_shield": shield,
                            "eval_driver": edriver,
                            "seeds": len(cells),
                            "episodes": int(sum(c["episodes"] for c in cells)),
                            "violation_rate": avg("violation_rate_steps"),
                            "intervention_rate": avg("intervention_rate") if shield else float("nan"),
                            "mean_stage_cost": cost,
                            "stage_cost_to_dfmpc": cost / ref_cost
                            if ref_cost and math.isfinite(ref_cost)
                            else float("nan"),
                            "mean_return": avg("mean_return"),
                        }
                    )
    return rows

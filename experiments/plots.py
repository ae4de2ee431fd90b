"""The figures: an evaluation's (``failure_rates.png``, ``costs.png``, ``solve_times.png``) and an
experiment's learning curves (``curves.png``/``.pdf``)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..agents.specs import LEARNED
from ..core.files import write_atomic
from .curves import CURVE_LABELS, CURVE_METRICS

if TYPE_CHECKING:
    from .experiment_config import ExperimentConfig


def plot_results(out: Path, rows: list[dict[str, Any]], records: list[dict[str, Any]]) -> None:
    """``failure_rates.png`` (failing episodes per controller and driver), ``costs.png`` (stage cost per
    episode) and ``solve_times.png`` (solve time per step) in ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    drivers = list(dict.fromkeys(r["driver"] for r in rows))
    _plot_failure_rates(out / "failure_rates.png", rows, controllers, drivers)
    _plot_costs(out / "costs.png", records, controllers, drivers)
    _plot_solve_times(out / "solve_times.png", records, controllers)


def _plot_failure_rates(path: Path, rows: list[dict[str, Any]], controllers: list[str], drivers: list[str]) -> None:
    import matplotlib.pyplot as plt

    colors = plt.get_cmap("tab10")
    fig, ax = plt.subplots(figsize=(max(6, 1.1 * len(controllers) * len(drivers) / 2), 3.8))
    width = 0.8 / max(1, len(drivers))
    for j, d in enumerate(drivers):
        xs, ys, lo, hi = [], [], [], []
        for i, c in enumerate(controllers):
            r = next(r for r in rows if r["controller"] == c and r["driver"] == d)
            if r["episodes"] == 0:
                continue
            xs.append(i + (j - (len(drivers) - 1) / 2) * width)
            ys.append(r["failure_rate_episodes"])
            lo.append(r["failure_rate_episodes"] - r["failure_rate_episodes_ci_low"])
            hi.append(r["failure_rate_episodes_ci_high"] - r["failure_rate_episodes"])
        ax.bar(xs, ys, width=width, yerr=[lo, hi], capsize=2, color=colors(j), label=d)
    ax.set_xticks(range(len(controllers)))
    ax.set_xticklabels([_label(c) for c in controllers], rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("failing episodes\n(95 % Wilson CI)")
    ax.set_ylim(0, 1.05)
    ax.legend(title="driver", fontsize=7)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def _plot_costs(path: Path, records: list[dict[str, Any]], controllers: list[str], drivers: list[str]) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(max(6, 0.9 * len(controllers)), 3.6))
    data = [
        [r["stage_cost"] for r in records if r["controller"] == c and r.get("applicable", True) and "stage_cost" in r]
        for c in controllers
    ]
    ax.boxplot([d if d else [np.nan] for d in data], showfliers=False)
    ax.set_xticks(range(1, len(controllers) + 1))
    ax.set_xticklabels([_label(c) for c in controllers], rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("closed-loop stage cost  sum l(x_k, u_k)")
    ax.set_yscale("log")
    ax.set_title(f"per episode, all drivers pooled ({', '.join(drivers)})", fontsize=9)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def _plot_solve_times(path: Path, records: list[dict[str, Any]], controllers: list[str]) -> None:
    import matplotlib.pyplot as plt

    colors = plt.get_cmap("tab10")
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for i, c in enumerate(controllers):
        t = np.concatenate(
            [np.asarray(r.get("solve_times", []), float) for r in records if r["controller"] == c] or [np.zeros(0)]
        )
        if t.size:
            ax.hist(
                t * 1e3, bins=np.logspace(-1, 4, 60).tolist(), histtype="step", color=colors(i % 10), label=_label(c)
            )
    ax.set_xscale("log")
    ax.set_xlabel("solve time per step [ms]")
    ax.set_ylabel("steps")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    else:  # no controller of this evaluation solves anything (random, brake, agents without the shield)
        ax.text(0.5, 0.5, "no solver ran", transform=ax.transAxes, ha="center", va="center")
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def _label(controller: str) -> str:
    """A short plot label: ``ppo:runs/ppo_shield/model.zip+shield`` -> ``ppo:ppo_shield+shield``."""
    head, sep, rest = controller.partition(":")
    if not sep or head not in LEARNED:
        return controller
    path, plus, shield = rest.partition("+")
    p = Path(path)
    name = p.parent.name if p.stem == "model" and p.parent.name else p.stem
    return f"{head}:{name}{plus}{shield}"


def _save(fig: Any, path: Path) -> None:
    write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=130, bbox_inches="tight"))


#: Line styles and markers of the variants (identical curves stay visible over each other).
_STYLES = ("-", "--", ":", "-.")
_MARKERS = ("o", "s", "^", "v", "D", "x")


def plot_curves(cfg: ExperimentConfig, rows: list[dict[str, Any]], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..core.files import write_atomic as _w

    drivers = list(cfg.drivers)
    fig, axes = plt.subplots(
        len(drivers), len(CURVE_METRICS), figsize=(3.2 * len(CURVE_METRICS), 2.6 * len(drivers)), squeeze=False
    )
    colors = plt.get_cmap("tab10")
    for i, d in enumerate(drivers):
        for j, m in enumerate(CURVE_METRICS):
            ax = axes[i][j]
            for c, variant in enumerate(cfg.variants):
                sel = [r for r in rows if r["variant"] == variant and r["driver"] == d and r["metric"] == m]
                x = np.array([r["step"] for r in sel], float)
                y = np.array([r["mean"] for r in sel], float)
                lo = np.array([r["ci_low"] for r in sel], float)
                hi = np.array([r["ci_high"] for r in sel], float)
                ax.plot(
                    x,
                    y,
                    color=colors(c % 10),
                    label=variant,
                    lw=1.4,
                    ls=_STYLES[c % len(_STYLES)],
                    marker=_MARKERS[c % len(_MARKERS)],
                    ms=3,
                    markevery=(c % 3, 3),  # offset markers: two identical curves both show
                )
                ax.fill_between(x, lo, hi, color=colors(c % 10), alpha=0.2, lw=0)
            ax.set_title(CURVE_LABELS[m], fontsize=9)
            ax.set_xlabel("training steps", fontsize=8)
            ax.tick_params(labelsize=7)
            if m == "stage_cost":
                ax.set_yscale("log")
            elif m != "return":
                ax.set_ylim(bottom=0.0)  # counts, rates and corrections are >= 0 (the t-interval is not)
            if j == 0:
                ax.set_ylabel(f"driver {d}", fontsize=8)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 5), fontsize=8, frameon=False)
    fig.suptitle(f"{cfg.name}: mean and 95 % CI over {len(cfg.seeds)} seeds", fontsize=10)
    fig.tight_layout(rect=(0.0, 0.06 + 0.04 * ((len(labels) - 1) // 5), 1.0, 1.0))
    for ext in ("png", "pdf"):
        _w(out / f"curves.{ext}", lambda tmp: fig.savefig(tmp, dpi=140, bbox_inches="tight"))
    plt.close(fig)

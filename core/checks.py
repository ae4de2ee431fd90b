"""Checks of the paper's assumptions, each returning a report with the numbers behind it.

* Assumption 1 - the prediction sets shrink: ``V_{i-1|k+1} ⊆ V_{i|k}``, ``O_{i-1|k+1} ⊆ O_{i|k}``.
* Assumption 2 - ``X_f`` compact, origin in its interior, ``kappa X_f ⊆ U``, invariance under
  ``A + B kappa``.
* Assumption 3 - ``O_{N|k} ⊆ O_f ⊆ {o : F x + G o <= g  for all x in X_f}``.
* Assumption 6 - ``V_f(A_K x) - V_f(x) <= -l(x, kappa x)`` (quadratic: a matrix inequality).
* Assumption 7 (ball) - ``bold O_k`` contains a ball; measured in the environment-input
  coordinates, where the set can be full-dimensional (see :mod:`dfmpc.core.prediction`), and within
  the affine hull of ``W_k`` when components are fixed (an event's indicator outside its window).

Containment tests are LPs (support functions).  ``check_assumptions(scenario)`` bundles them;
``dfmpc check`` prints the bundle and exits non-zero when one fails.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from .errors import AssumptionError, DFMPCError
from .polytope import Polytope
from .scenario import Scenario

TOL = 1e-7


@dataclass
class AssumptionReport:
    """One assumption: verdict, a one-line summary and the numbers behind it."""

    name: str
    holds: bool
    summary: str
    numbers: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return _jsonable(asdict(self))


@dataclass
class AssumptionsReport:
    scenario: str
    reports: list[AssumptionReport]

    @property
    def holds(self) -> bool:
        return all(r.holds for r in self.reports)

    def failed(self) -> list[AssumptionReport]:
        return [r for r in self.reports if not r.holds]

    def to_dict(self) -> dict[str, Any]:
        return {"scenario": self.scenario, "holds": self.holds, "assumptions": [r.to_dict() for r in self.reports]}

    def format(self) -> str:
        lines = [f"Assumptions of the paper for scenario '{self.scenario}':"]
        for r in self.reports:
            mark = "holds " if r.holds else "FAILS "
            lines.append(f"  [{mark}] {r.name}: {r.summary}")
        lines.append("All assumptions hold." if self.holds else f"{len(self.failed())} assumption(s) fail.")
        return "\n".join(lines)


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if np.isfinite(v) else str(v)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def _excess(outer: tuple[np.ndarray, np.ndarray], inner: tuple[np.ndarray, np.ndarray]) -> float:
    """Containment excess of ``inner`` in ``outer``; identical descriptions need no LP."""
    if (
        outer[0] is inner[0]
        and outer[1] is inner[1]
        or (np.array_equal(outer[0], inner[0]) and np.array_equal(outer[1], inner[1]))
    ):
        return 0.0
    return Polytope(*outer).containment_excess(Polytope(*inner))


def check_assumption_1(scenario: Scenario, k_max: int | None = None) -> AssumptionReport:
    """Shrinking predictions, tested for ``k = 0..k_max`` (default ``2 N``)."""
    N = scenario.N
    k_max = 2 * N if k_max is None else k_max
    pred = scenario.prediction
    o = scenario.o0
    worst_v, worst_o, where = -np.inf, -np.inf, None
    for k in range(k_max):
        Vk, Vk1 = pred.input_sets(k, o), pred.input_sets(k + 1, o)
        Ok, Ok1 = pred.state_sets(k, o), pred.state_sets(k + 1, o)
        for i in range(1, N):
            e = _excess(Vk[i], Vk1[i - 1])
            if e > worst_v:
                worst_v = e
                if e > TOL:
                    where = ("V", k, i)
        for i in range(1, N + 1):
            e = _excess(Ok[i], Ok1[i - 1])
            if e > worst_o:
                worst_o = e
                if e > TOL and where is None:
                    where = ("O", k, i)
    holds = worst_v <= TOL and worst_o <= TOL
    summary = (
        f"V_(i-1|k+1) ⊆ V_(i|k) and O_(i-1|k+1) ⊆ O_(i|k) for k < {k_max} (largest excess {max(worst_v, worst_o):.2e})"
        if holds
        else f"containment fails at {where[0]}, k = {where[1]}, i = {where[2]} (excess {max(worst_v, worst_o):.3g})"  # type: ignore[index]
    )
    return AssumptionReport(
        "Assumption 1 (shrinking predictions)",
        bool(holds),
        summary,
        {"k_checked": k_max, "max_excess_V": worst_v, "max_excess_O": worst_o},
    )


def check_assumption_2(scenario: Scenario) -> AssumptionReport:
    term = scenario.terminal
    X_f, kappa = term.X_f, term.kappa
    A_K = scenario.A + scenario.B @ kappa
    rho = float(np.max(np.abs(np.linalg.eigvals(A_K))))
    bounded = X_f.is_bounded()
    origin_margin = float(np.min(X_f.h)) if X_f.n_rows else np.inf  # H 0 <= h strictly
    # kappa X_f ⊆ U
    KU = Polytope(scenario.U.H @ kappa, scenario.U.h)
    excess_u = KU.containment_excess(X_f)
    # invariance: (A + B kappa) X_f ⊆ X_f  <=>  X_f ⊆ preimage
    excess_inv = X_f.preimage(A_K).containment_excess(X_f)
    holds = bounded and origin_margin > 0 and excess_u <= TOL and excess_inv <= TOL and rho < 1
    lo, hi = X_f.bounding_box()
    summary = (
        f"X_f has {X_f.n_rows} half-spaces, spans {np.round(lo, 3).tolist()} to {np.round(hi, 3).tolist()}; "
        f"origin margin {origin_margin:.3g}, kappa X_f ⊆ U (excess {excess_u:.1e}), "
        f"invariant (excess {excess_inv:.1e}), "
        f"spectral radius of A + B kappa {rho:.3f}"
    )
    return AssumptionReport(
        "Assumption 2 (terminal region)",
        bool(holds),
        summary,
        {
            "halfspaces": X_f.n_rows,
            "bounded": bounded,
            "origin_margin": origin_margin,
            "input_excess": excess_u,
            "invariance_excess": excess_inv,
            "spectral_radius": rho,
            "box_lower": lo,
            "box_upper": hi,
            "kappa": kappa,
            "P": term.P,
        },
    )


def check_assumption_3(scenario: Scenario, k_max: int | None = None) -> AssumptionReport:
    term = scenario.terminal
    X_f = term.X_f
    target = scenario.target_region
    F, G, g = scenario.F, scenario.G, scenario.g
    # O_f ⊆ {o : F x + G o <= g for all x in X_f}: per row, max_x F_r x + max_o G_r o <= g_r
    excess = []
    for r in range(F.shape[0]):
        fx = X_f.support(F[r]) if np.any(F[r]) else 0.0
        go = target.support(G[r]) if np.any(G[r]) else 0.0
        excess.append(fx + go - g[r])
    row_excess = np.asarray(excess)
    # O_{N|k} ⊆ O_f for k = 0..k_max
    N = scenario.N
    k_max = 2 * N if k_max is None else k_max
    worst = -np.inf
    target_padded = scenario.prediction.state_sets(10**6, scenario.o0)[N]
    for k in range(k_max):
        ONk = scenario.prediction.state_sets(k, scenario.o0)[N]
        if np.array_equal(ONk[0], target_padded[0]) and np.array_equal(ONk[1], target_padded[1]):
            worst = max(worst, 0.0)
            continue
        worst = max(worst, target.containment_excess(Polytope(*ONk)))
    holds = bool(np.max(row_excess) <= TOL and worst <= TOL)
    summary = (
        f"every constraint row holds on X_f x O_f (largest row value - g {np.max(row_excess):.3g}); "
        f"O_(N|k) ⊆ O_f for k < {k_max} (excess {worst:.1e})"
    )
    return AssumptionReport(
        "Assumption 3 (target region)",
        holds,
        summary,
        {"row_excess": row_excess, "prediction_excess": worst, "k_checked": k_max},
    )


def check_assumption_6(scenario: Scenario) -> AssumptionReport:
    term = scenario.terminal
    A_K = scenario.A + scenario.B @ term.kappa
    # V_f(A_K x) - V_f(x) + l(x, kappa x) = x' D x <= 0 for all x  <=>  D <= 0
    D = A_K.T @ term.P @ A_K - term.P + scenario.Q + term.kappa.T @ scenario.R @ term.kappa
    lam = float(np.max(np.linalg.eigvalsh(0.5 * (D + D.T))))
    pd = float(np.min(np.linalg.eigvalsh(term.P)))
    holds = lam <= 1e-8 and pd > 0
    return AssumptionReport(
        "Assumption 6 (terminal cost decrease)",
        bool(holds),
        f"largest eigenvalue of A_K'PA_K - P + Q + kappa'R kappa is {lam:.2e}; P positive definite (min eig {pd:.3g})",
        {"max_eigenvalue": lam, "min_eig_P": pd},
    )


def check_ball(scenario: Scenario, trajectory: np.ndarray | None = None, min_radius: float = 1e-6) -> AssumptionReport:
    """Assumption 7: Chebyshev radius of ``W_k`` along a trajectory of ``o(k)`` (default: k = 0),
    measured in the affine hull of ``W_k``.

    A set with implicit equalities (an event's indicator fixed outside its window, its inputs
    summing to one) has no interior, yet those directions are data, not uncertainty: the policy's
    feedback on them multiplies known values.  The ball that Proposition 3 needs to bound ``K`` is
    then a ball of the hull's dimension in the relative interior (:meth:`Polytope.in_affine_hull`).
    Without implicit equalities the two radii agree.
    """
    states = [scenario.o0] if trajectory is None else list(np.asarray(trajectory, float))
    radii, full, dims = [], [], []
    for k, o in enumerate(states):
        W = scenario.admissible.build(k, o).polytope()
        full.append(W.chebyshev()[1])
        try:
            hull, _, Z = W.in_affine_hull()
        except DFMPCError:  # empty W_k
            radii.append(-np.inf)
            dims.append(0)
            continue
        radii.append(hull.chebyshev()[1] if Z.shape[1] else 0.0)
        dims.append(int(Z.shape[1]))
    radii_arr = np.asarray(radii, float)
    r_min = float(np.min(radii_arr))
    holds = bool(r_min > min_radius)
    dim = int(scenario.N * scenario.m_o)
    fixed = dim - min(dims)
    where = f" in its affine hull (dimension {min(dims)} of {dim})" if fixed else ""
    return AssumptionReport(
        "Assumption 7 (ball in the admissible set)",
        holds,
        f"smallest Chebyshev radius of W_k{where} over {len(states)} step(s): {r_min:.4g} m/s^2 (input coordinates)",
        {
            "radii": radii_arr,
            "min_radius": r_min,
            "threshold": min_radius,
            "full_dimensional_radii": np.asarray(full, float),
            "hull_dimensions": np.asarray(dims),
            "dimension": dim,
        },
    )


def check_assumptions(scenario: Scenario, trajectory: np.ndarray | None = None) -> AssumptionsReport:
    """All checks for a scenario (Assumptions 1, 2, 3, 6 and the ball assumption)."""
    reports = [check_assumption_1(scenario)]
    try:
        _ = scenario.terminal  # built lazily: the construction itself is the check
    except DFMPCError as exc:  # no terminal set at all: Assumption 2 fails, 3 and 6 cannot be checked
        reports.append(
            AssumptionReport("Assumption 2 (terminal region)", False, f"no terminal set: {exc}", {"error": str(exc)})
        )
        reports.append(AssumptionReport("Assumption 3 (target region)", False, "not checked: no terminal set", {}))
        reports.append(
            AssumptionReport("Assumption 6 (terminal cost decrease)", False, "not checked: no terminal set", {})
        )
    else:
        reports += [check_assumption_2(scenario), check_assumption_3(scenario), check_assumption_6(scenario)]
    reports.append(check_ball(scenario, trajectory))
    return AssumptionsReport(scenario.name, reports)


def require_assumptions(scenario: Scenario, trajectory: np.ndarray | None = None) -> AssumptionsReport:
    """Strict construction: raise :class:`AssumptionError` naming the first failed assumption."""
    report = check_assumptions(scenario, trajectory)
    failed = report.failed()
    if failed:
        first = failed[0]
        raise AssumptionError(first.name, first.summary, report)
    return report

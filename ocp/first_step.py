"""First-step policies robust for every initial state in a box, computed once per scenario.

A randomized episode starts from ``x(0) = x0 + delta_x``, ``o(0) = o0 + delta_o`` with the offset
``delta = (delta_x, delta_o)`` in a box.  The right-hand side of ``W_0`` is affine in ``o(0)``
(:meth:`~dfmpc.core.prediction.AdmissibleSetBuilder.affine`) and the constant of every robust row
is affine in ``(x(0), o(0))`` (:meth:`~dfmpc.ocp.structure.OCPStructure.d`), so the pairs
``(w, delta)`` of an admissible environment trajectory and a start form one polytope::

    Z = { (w, delta) :  P w + Qo delta_o <= q0 - Qo o0,   delta in box,
                        o0 + delta_o in O(0),   F (x0 + delta_x) + G (o0 + delta_o) <= g }.

A policy ``u = mu + M w + L delta`` (``M`` strictly block lower triangular as in eq. inputParam2,
``L`` free: the start is known when the first input is applied) whose every row holds over ``Z``
is feasible from every start of the box: at the start ``delta`` it is the ordinary policy
``(mu + L delta, M)`` of ``Pi_0(x(0), o(0))``.  Each row is dualized against ``Z`` (LP duality,
as in :mod:`dfmpc.ocp.dualized`), which gives one sparse QP solved by PIQP (Clarabel as fallback).

Nothing here is trusted online: the caller certifies the policy row by row over ``W_0`` at the
actual start (:func:`dfmpc.ocp.candidate.check_candidate`) before using it.  The QP's multipliers
help with that: the part ``lambda_W`` of row ``j``'s multipliers on the rows of ``W_0`` satisfies
``P' lambda_W = a_j`` (the other rows of ``Z`` involve ``delta`` only), so ``q(o(0))' lambda_W`` bounds
the row's worst case over ``W_0(o(0))`` at every start by weak duality: one matrix product certifies
every row that it proves, and only the others need an LP.  The policies are
cached on disk (:func:`load_or_compute`), keyed by a hash of every number that enters the QP, so a
cache written for another scenario, another box or another version of this code is never read.
"""

from __future__ import annotations

import hashlib
import logging
import os
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from ..core.errors import ValidationError
from .qp import QPSettings, solve_qp
from .structure import OCPStructure

log = logging.getLogger("dfmpc.ocp")

#: The policies the filter computes: the MPC cost's (the DFMPC's own first move, robust for every
#: start) and the two that push the first input to either end of the safe interval.
OBJECTIVES = ("mpc", "min_u0", "max_u0")
#: Bump when the QP or the file layout changes: older cache files are then recomputed.
FORMAT = 2
#: Weight of the regularizer that makes each QP strongly convex (scaled cost units).
REGULARIZATION = 1e-7
#: The iteration limit of the joint QPs (solved once per scenario and box, so generous).
MAX_ITER = 500


@dataclass(frozen=True)
class StartBox:
    """The initial states ``(x0 + delta_x, o0 + delta_o)`` with ``lower <= delta <= upper``.

    ``lower`` and ``upper`` are offsets from the nominal start ``(x0, o0)`` [m, m/s], ordered as
    ``(delta_x, delta_o)``.
    """

    x0: np.ndarray
    o0: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    def __post_init__(self) -> None:
        for name in ("x0", "o0", "lower", "upper"):
            a = np.array(getattr(self, name), float).reshape(-1)
            if not np.all(np.isfinite(a)):
                raise ValidationError(f"start_box.{name}", "finite values", a)
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        n = self.x0.size + self.o0.size
        for name in ("lower", "upper"):
            if getattr(self, name).size != n:
                raise ValidationError(f"start_box.{name}", f"{n} offsets (x then o)", getattr(self, name))
        if np.any(self.lower > self.upper):
            raise ValidationError("start_box", "lower <= upper", (self.lower.tolist(), self.upper.tolist()))

    @classmethod
    def around(cls, x0: np.ndarray, o0: np.ndarray, low: np.ndarray, high: np.ndarray) -> StartBox:
        """The box of absolute initial states ``[low, high]`` (x then o) around ``(x0, o0)``."""
        nominal = np.concatenate([np.asarray(x0, float), np.asarray(o0, float)])
        return cls(x0, o0, np.asarray(low, float) - nominal, np.asarray(high, float) - nominal)

    def offset(self, x: np.ndarray, o: np.ndarray, tol: float = 1e-9) -> np.ndarray | None:
        """``delta`` of the start ``(x, o)``, or ``None`` when it lies outside the box."""
        delta = np.concatenate([np.asarray(x, float) - self.x0, np.asarray(o, float) - self.o0])
        if np.any(delta < self.lower - tol) or np.any(delta > self.upper + tol):
            return None
        return delta


@dataclass(frozen=True)
class FirstStepPolicy:
    """``u = mu + M w + L delta``: robust over ``Z`` for the objective ``name`` (see :data:`OBJECTIVES`)."""

    name: str
    mu: np.ndarray
    M: np.ndarray
    L: np.ndarray
    #: Multipliers of every row of the OCP (``OCPStructure`` order) on the rows of ``W_0`` (``builder.affine(0)``
    #: order), shape ``(n_rows, rows of W_0)``: certificates to be verified online (module docstring).
    multipliers: np.ndarray | None = None

    def at(self, delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The ordinary policy ``(mu + L delta, M)`` of ``Pi_0`` at the start with offset ``delta``."""
        return self.mu + self.L @ np.asarray(delta, float), self.M


@dataclass(frozen=True)
class FirstStepPolicies:
    """The policies of one scenario and start box, with the content key they were computed for."""

    key: str
    box: StartBox
    policies: tuple[FirstStepPolicy, ...]
    compute_time: float = 0.0


def joint_polytope(structure: OCPStructure, box: StartBox) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(Pz, qz, w_row)`` of ``Z`` in ``(w, delta)`` (module docstring), without the rows that the box
    of ``V`` and of ``delta`` already implies (they can never be active); ``w_row[i]`` is the row of
    ``W_0`` that row ``i`` of ``Z`` comes from (``-1`` for the rows on ``delta`` alone)."""
    sc = structure.scenario
    n_x, n_o = sc.n_x, sc.n_o
    P, q0, Qo = sc.admissible.affine(0)
    nw = P.shape[1]
    nd = n_x + n_o
    W0 = sc.admissible.build(0, box.o0)
    rows = [np.hstack([P, np.zeros((P.shape[0], n_x)), Qo])]
    rhs = [q0 - Qo @ box.o0]
    eye = np.eye(nd)
    rows += [np.hstack([np.zeros((nd, nw)), eye]), np.hstack([np.zeros((nd, nw)), -eye])]
    rhs += [box.upper, -box.lower]
    O0 = sc.O(0)
    rows.append(np.hstack([np.zeros((O0.H.shape[0], nw + n_x)), O0.H]))
    rhs.append(O0.h - O0.H @ box.o0)
    rows.append(np.hstack([np.zeros((sc.F.shape[0], nw)), sc.F, sc.G]))
    rhs.append(sc.g - sc.F @ box.x0 - sc.G @ box.o0)
    Pz, qz = np.vstack(rows), np.concatenate(rhs)
    w_row = np.concatenate([np.arange(P.shape[0]), np.full(Pz.shape[0] - P.shape[0], -1)])
    nonzero = np.linalg.norm(Pz, axis=1) > 0
    Pz, qz, w_row = Pz[nonzero], qz[nonzero], w_row[nonzero]
    lo = np.concatenate([W0.lower, box.lower])
    hi = np.concatenate([W0.upper, box.upper])
    implied = np.maximum(Pz * lo, Pz * hi).sum(axis=1) <= qz - 1e-12
    single = np.count_nonzero(Pz, axis=1) == 1  # the box rows themselves stay
    keep = ~implied | single
    return Pz[keep], qz[keep], w_row[keep]


def content_key(structure: OCPStructure, box: StartBox, objectives: Sequence[str], backoff: float) -> str:
    """SHA-256 of every number that enters the QPs (and of :data:`FORMAT`)."""
    sc = structure.scenario
    h = hashlib.sha256()
    h.update(f"dfmpc-first-step/{FORMAT}/{','.join(objectives)}/{backoff!r}/{structure.N}".encode())
    Pz, qz, _ = joint_polytope(structure, box)
    W0 = sc.admissible.build(0, box.o0)
    arrays = (
        structure.Gam,
        structure.Sw,
        structure.Dx,
        structure.Do,
        structure.d0,
        structure.mask,
        structure.Hu,
        structure.Abar,
        structure.Bbar,
        structure.Qbar,
        Pz,
        qz,
        sc.nominal_chooser(W0),
        box.x0,
        box.o0,
        box.lower,
        box.upper,
    )
    for a in arrays:
        a = np.ascontiguousarray(a, dtype=float)
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _compute(structure: OCPStructure, box: StartBox, objectives: Sequence[str], backoff: float) -> FirstStepPolicies:
    """Solve one QP per objective (module docstring; :data:`MAX_ITER`).  An objective whose QP fails
    is left out (logged); the result may hold no policy at all, and the filter then takes the exact path."""
    unknown = [o for o in objectives if o not in OBJECTIVES]
    if unknown:
        raise ValidationError("objectives", f"names among {list(OBJECTIVES)}", unknown)
    if structure.m != 1 and any(o != "mpc" for o in objectives):
        raise ValidationError("objectives", "only 'mpc' for more than one input", list(objectives))
    t0 = time.perf_counter()
    key = content_key(structure, box, objectives, backoff)
    problem = _JointQP(structure, box, backoff)
    out = []
    for name in objectives:
        pol = problem.solve(name, QPSettings(max_iter=MAX_ITER))
        if pol is None:
            log.warning("the first-step policy %r did not solve; starts take the exact path for it", name)
        else:
            out.append(pol)
    return FirstStepPolicies(key, box, tuple(out), time.perf_counter() - t0)


class _JointQP:
    """The QP of the module docstring in PIQP's form, built once for all objectives."""

    def __init__(self, structure: OCPStructure, box: StartBox, backoff: float) -> None:
        st = structure
        sc = st.scenario
        self.st, self.box = st, box
        Pz, qz, self.w_row = joint_polytope(st, box)
        self.n_W = sc.admissible.affine(0)[0].shape[0]
        nZ, nz = Pz.shape
        self.nZ = nZ
        nw = st.N * st.m_o
        nd = nz - nw
        nR = st.n_rows
        n_mu, n_M = st.n_mu, st.n_M
        n_L = n_mu * nd
        self.n_mu, self.n_M, self.n_L, self.nd = n_mu, n_M, n_L, nd
        n_th = n_mu + n_M + n_L
        self.n_th = n_th
        n_var = n_th + nR * nZ
        # equalities per row j:  Pz' lam_j - [Gam_j M, Gam_j L]' = [Sw_j, Dx_j, Do_j]'
        r_idx, c_idx, vals = [], [], []
        for j in range(nR):
            base = j * nz
            for e in range(n_M):
                g = st.Gam_t[j, e]
                if g != 0:
                    r_idx.append(base + st.midx[e, 1])
                    c_idx.append(n_mu + e)
                    vals.append(-g)
            for t in np.flatnonzero(st.Gam[j]):
                for c in range(nd):
                    r_idx.append(base + nw + c)
                    c_idx.append(n_mu + n_M + t * nd + c)
                    vals.append(-st.Gam[j, t])
        D = sp.csc_matrix((vals, (r_idx, c_idx)), shape=(nR * nz, n_var))
        lam = sp.kron(sp.eye(nR, format="csr"), sp.csr_matrix(Pz.T), format="csr")
        self.Aeq = (D + sp.hstack([sp.csr_matrix((nR * nz, n_th)), lam], format="csc")).tocsc()
        self.beq = np.hstack([st.Sw, st.Dx, st.Do]).ravel()
        # inequalities  qz' lam_j + Gam_j mu <= -d_j(x0, o0) - backoff
        top = sp.hstack([sp.csr_matrix(st.Gam), sp.csr_matrix((nR, n_M + n_L))], format="csr")
        qblock = sp.kron(sp.eye(nR, format="csr"), sp.csr_matrix(qz[None, :]), format="csr")
        self.Gin = sp.hstack([top, qblock], format="csc")
        self.hin = -st.d(box.x0, box.o0) - backoff
        self.lo = np.concatenate([np.full(n_th, -np.inf), np.zeros(nR * nZ)])
        self.n_var = n_var
        W0 = sc.admissible.build(0, box.o0)
        self.w_hat = sc.nominal_chooser(W0)

    def solve(self, name: str, settings: QPSettings) -> FirstStepPolicy | None:
        st = self.st
        n_th, n_var, n_mu = self.n_th, self.n_var, self.n_mu
        n_theta = st.n_theta  # (mu, M) without L
        diag = np.zeros(n_var)
        diag[:n_th] = REGULARIZATION
        c = np.zeros(n_var)
        if name == "mpc":
            H, f, c0 = st.cost(self.box.x0, self.w_hat)
            scale = 1.0 / max(1.0, c0)
            Pq = sp.lil_matrix((n_var, n_var))
            Pq[:n_theta, :n_theta] = 2 * scale * H
            Pq = Pq.tocsc() + sp.diags(2 * diag)
            c[:n_theta] = 2 * scale * f
        else:
            Pq = sp.diags(2 * diag).tocsc()
            c[0] = 1.0 if name == "min_u0" else -1.0
        res = solve_qp(Pq, c, self.Aeq, self.beq, self.Gin, self.hin, self.lo, None, settings)
        if not res.ok or res.x is None:
            log.info("first-step policy %r: QP status %s (%s)", name, res.status, res.attempts)
            return None
        z = res.x
        mu = z[:n_mu].copy()
        M = np.zeros(st.mask.shape)
        M[st.mask] = z[n_mu : n_mu + self.n_M]
        L = z[n_mu + self.n_M : n_th].reshape(n_mu, self.nd).copy()
        lam = np.maximum(z[n_th:].reshape(st.n_rows, self.nZ), 0.0)
        on_w = self.w_row >= 0
        multipliers = np.zeros((st.n_rows, self.n_W))
        multipliers[:, self.w_row[on_w]] = lam[:, on_w]
        return FirstStepPolicy(name, mu, M, L, multipliers)


# ----------------------------------------------------------------------------- the disk cache
def cache_dir() -> Path:
    """``$DFMPC_CACHE_DIR``, else ``$XDG_CACHE_HOME/dfmpc``, else ``~/.cache/dfmpc``."""
    env = os.environ.get("DFMPC_CACHE_DIR")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "dfmpc"


def cache_path(key: str, folder: Path | None = None) -> Path:
    return (folder or cache_dir()) / f"first-step-{key[:24]}.npz"


def save(policies: FirstStepPolicies, path: Path) -> Path:
    """Write ``policies`` to ``path`` atomically (processes that compute the same file race safely)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    data: dict[str, np.ndarray] = {
        "key": np.array(policies.key),
        "names": np.array([p.name for p in policies.policies]),
        "lower": policies.box.lower,
        "upper": policies.box.upper,
        "x0": policies.box.x0,
        "o0": policies.box.o0,
    }
    for i, p in enumerate(policies.policies):
        data[f"mu{i}"], data[f"M{i}"], data[f"L{i}"] = p.mu, p.M, p.L
        if p.multipliers is not None:
            data[f"lam{i}"] = p.multipliers
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **data)  # type: ignore[arg-type]
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


class CacheError(ValueError):
    """A first-step cache file that cannot be used: unreadable, or written for other content."""


def load(path: Path, key: str, structure: OCPStructure) -> FirstStepPolicies:
    """Read a cache file; :class:`CacheError` when it is unreadable, malformed or has another key."""
    try:
        with np.load(path, allow_pickle=False) as data:
            stored = str(data["key"])
            if stored != key:
                raise CacheError(f"{path}: written for content key {stored[:16]}..., expected {key[:16]}...")
            box = StartBox(data["x0"], data["o0"], data["lower"], data["upper"])
            names = [str(n) for n in data["names"]]
            pols = []
            n_mu, nd = structure.n_mu, box.lower.size
            n_W = structure.scenario.admissible.affine(0)[0].shape[0]
            for i, name in enumerate(names):
                mu, M, L = (np.array(data[f"{a}{i}"], float) for a in ("mu", "M", "L"))
                if (
                    name not in OBJECTIVES
                    or mu.shape != (n_mu,)
                    or M.shape != structure.mask.shape
                    or L.shape != (n_mu, nd)
                    or not all(np.all(np.isfinite(a)) for a in (mu, M, L))
                    or np.any(M[~structure.mask] != 0)
                ):
                    raise CacheError(f"{path}: policy {i} ({name!r}) is malformed")
                lam = np.array(data[f"lam{i}"], float) if f"lam{i}" in data else None
                if lam is not None and (
                    lam.shape != (structure.n_rows, n_W) or not np.all(np.isfinite(lam)) or np.any(lam < 0)
                ):
                    raise CacheError(f"{path}: the multipliers of policy {i} ({name!r}) are malformed")
                pols.append(FirstStepPolicy(name, mu, M, L, lam))
    except CacheError:
        raise
    except Exception as exc:  # zip, npy or key errors: a damaged file
        raise CacheError(f"{path}: unreadable ({type(exc).__name__}: {exc})") from exc
    return FirstStepPolicies(key, box, tuple(pols))


def load_or_compute(
    structure: OCPStructure,
    box: StartBox,
    objectives: Sequence[str] = OBJECTIVES,
    backoff: float = 1e-6,
    *,
    folder: Path | None = None,
    use_disk: bool = True,
) -> FirstStepPolicies:
    """The policies from the disk cache, else computed (and written).  A damaged file, or one with
    another content key, is recomputed and overwritten, with a warning."""
    key = content_key(structure, box, objectives, backoff)
    path = cache_path(key, folder)
    if use_disk and path.exists():
        try:
            return load(path, key, structure)
        except CacheError as exc:
            log.warning("first-step policy cache not used, recomputing: %s", exc)
    policies = _compute(structure, box, objectives, backoff)
    if use_disk:
        try:
            save(policies, path)
        except OSError as exc:  # a read-only home: the policies still work, only not cached
            log.warning("could not write the first-step policy cache %s: %s", path, exc)
    return policies

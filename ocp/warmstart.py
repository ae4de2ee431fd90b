"""What one step already knows about its OCP before the solve: the warm start.

The closed loop checks the shifted candidate of Proposition 2 before it solves
(:func:`dfmpc.ocp.candidate.check_candidate`).  That check leaves behind a feasible policy, a
certified lower bound on each row's margin under it, the rows that are close to active and the
worst-case points of ``W_k`` it found.  :class:`WarmStart` carries them, frozen, from the check
to the solver (:meth:`dfmpc.ocp.rowgen.RowGenerationOCP.solve`) and to the safety filter's slice:
they change the work a solve does, never its result.
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np


def _frozen_array(a: np.ndarray | None) -> np.ndarray | None:
    if a is None:
        return None
    out = np.array(a, float)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class WarmStart:
    """Warm-start hints for one solve at ``(x(k), o(k), k)``.

    Attributes
    ----------
    rows:
        Labels of robust rows to dualize in the first master (rows near active under the candidate).
    points:
        Known points of ``W_k`` by row label (worst cases found by the check): rows outside the
        working set get a cutting plane at them.
    anchor:
        A policy ``theta = (mu, M)`` known to be in ``Pi_k`` (the checked candidate), or ``None``.
    margins:
        Certified lower bounds on every row's margin ``-(worst row value)`` under ``anchor``
        (``None`` unless every row was certified), in the row order of
        :class:`~dfmpc.ocp.structure.OCPStructure`.
    """

    rows: frozenset[Hashable] = frozenset()
    points: Mapping[Hashable, np.ndarray] = field(default_factory=lambda: MappingProxyType({}))
    anchor: np.ndarray | None = None
    margins: np.ndarray | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "rows", frozenset(self.rows))
        object.__setattr__(self, "points", MappingProxyType(dict(self.points)))
        object.__setattr__(self, "anchor", _frozen_array(self.anchor))
        object.__setattr__(self, "margins", _frozen_array(self.margins))

    @property
    def informed(self) -> bool:
        """Does it say anything about the working set?"""
        return bool(self.rows)


#: No information: the first solve of an episode.
COLD = WarmStart()

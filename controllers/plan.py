"""The state a closed loop carries, each as one type: a step's context and key, a plan, an offered
policy, and the cache of answers keyed by a step's exact inputs.

A tuple whose length depends on who made it is easy to misread; these dataclasses are what travels
between the receding-horizon loop (:mod:`dfmpc.controllers.receding`), the safety filter
(:mod:`dfmpc.controllers.filter`) and the baselines (:mod:`dfmpc.controllers.baselines`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import numpy as np

from ..core.errors import ValidationError
from ..ocp.solution import Solution


@dataclass(frozen=True)
class StepKey:
    """The exact inputs of a step, ``(k, x, o)`` as the bytes of their floats: equal only for the very
    same measurement (a cache of answers must never serve a neighbouring state)."""

    k: int
    x: bytes
    o: bytes


@dataclass(frozen=True, eq=False)
class StepContext:
    """One step's measurement: the ego state ``x``, the environment state ``o`` and the time index
    ``k``, validated (:func:`~dfmpc.controllers.base.validate_measurement`)."""

    x: np.ndarray
    o: np.ndarray
    k: int

    @property
    def key(self) -> StepKey:
        return StepKey(self.k, self.x.tobytes(), self.o.tobytes())


@dataclass(frozen=True, eq=False)
class Plan:
    """A controller's plan: the policy ``u = mu + M w`` decided at ``(x, o, k)``.

    ``M`` is ``None`` for an open-loop input sequence (the baselines); ``o`` is ``None`` where the
    plan does not depend on the environment's measurement (the baselines' sequence).
    """

    mu: np.ndarray
    M: np.ndarray | None
    x: np.ndarray
    o: np.ndarray | None
    k: int


@dataclass(frozen=True, eq=False)
class Offer:
    """A policy ``u = mu + M w`` that a caller offers the certified filter with a proposal (for
    example a DFMPC solve's ``mu`` and ``M``); ``source`` names it in the logs and ``info``."""

    mu: np.ndarray
    M: np.ndarray
    source: str = "offered"


@dataclass(frozen=True, eq=False)
class CachedStep:
    """An answer remembered for a step's exact inputs: its solutions and, where later steps build on
    it, the solver's warm state right after it (``None`` otherwise)."""

    solutions: Sequence[Solution] = ()
    warm: Any = None


V = TypeVar("V")


class ExactInputCache(Generic[V]):
    """A small FIFO cache keyed by a step's exact inputs (:class:`StepKey`)."""

    def __init__(self, size: int) -> None:
        if isinstance(size, bool) or not isinstance(size, int) or size < 0:
            raise ValidationError("cache_size", "an integer >= 0", size)
        self.size = size
        self._items: dict[StepKey, V] = {}

    def get(self, key: StepKey) -> V | None:
        return self._items.get(key) if self.size > 0 else None

    def __contains__(self, key: StepKey) -> bool:
        return key in self._items

    def put(self, key: StepKey, value: V) -> None:
        if self.size <= 0:
            return
        self._items[key] = value
        while len(self._items) > self.size:
            self._items.pop(next(iter(self._items)))

    def clear(self) -> None:
        self._items.clear()

    def items(self) -> dict[StepKey, V]:
        """A copy of the entries (oldest first)."""
        return dict(self._items)

    def set_items(self, items: dict[StepKey, V]) -> None:
        self._items = dict(items)

"""One BLAS thread per process, so that results do not depend on the thread count.

The package's linear algebra is small (tens to hundreds of unknowns): BLAS threads cost more than
they give there, compete with parallel workers for the cores, and make results depend on the thread
count (a threaded reduction sums in another order, which moves solver outputs by about 1e-11).
Values cached per scenario (admissible-set matrices, drivers' per-state results) would then carry
that dependence from one environment to the next in the same process.

:func:`single_threaded_blas` is called by every :class:`~dfmpc.envs.platoon.PlatoonEnv` and every
closed loop (:class:`~dfmpc.controllers.receding.RecedingHorizon`) when it is built, and by the
command line.  ``DFMPC_BLAS_THREADS=N`` in the environment sets another limit (``0``: leave the
process as it is).
"""

from __future__ import annotations

import os
from typing import Any

from .errors import ValidationError

__all__ = ["single_threaded_blas"]

_LIMIT: list[Any] = []  # kept alive: the limit lasts as long as its object


def single_threaded_blas() -> None:
    """Limit BLAS to one thread (or ``$DFMPC_BLAS_THREADS``) in this process and in the worker
    processes it starts; called once, later calls do nothing."""
    if _LIMIT:
        return
    raw = os.environ.get("DFMPC_BLAS_THREADS", "1")
    try:
        threads = int(raw)
        if threads < 0:
            raise ValueError
    except ValueError:
        raise ValidationError("DFMPC_BLAS_THREADS", "an integer >= 0 (0: no limit)", raw) from None
    if threads == 0:
        _LIMIT.append(None)
        return
    for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(name, str(threads))
    from threadpoolctl import threadpool_limits

    _LIMIT.append(threadpool_limits(limits=threads, user_api="blas"))

"""The one task runner of the experiments: local processes or Ray, with a progress bar.

``dfmpc evaluate`` runs one task per episode, ``dfmpc experiment`` one per training run.  With
``fresh=True`` every task gets a new worker process with one BLAS/OpenMP thread and a fixed hash
seed (:data:`WORKER_ENV`), on either backend: a training run's numbers then depend on its seed
only (PPO/SAC amplify round-off differences of the BLAS thread count, or of solver caches left by
earlier runs, into different trajectories).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Callable, Iterable

from ..core.errors import ValidationError
from ..core.threads import single_threaded_blas

__all__ = ["WORKER_ENV", "Workers", "end_with_parent", "run_tasks", "single_threaded_blas"]

WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "PYTHONHASHSEED": "0"}


def progress_bar(total: int, desc: str, unit: str, enabled: bool = True) -> Any:
    """A tqdm bar on a terminal; when stderr is a file or a pipe (a log), a plain line at every tenth of
    the work instead of tqdm's carriage returns, which such a log cannot show."""
    import sys

    from tqdm.auto import tqdm

    if enabled and not sys.stderr.isatty():
        return LineProgress(total, desc, unit)
    return tqdm(total=total, desc=desc, unit=unit, disable=not enabled)


class LineProgress:
    """Progress for logs: ``desc: done/total unit (p %), elapsed`` at every tenth of the work and at the end."""

    def __init__(self, total: int, desc: str, unit: str) -> None:
        import time

        self.total, self.desc, self.unit, self.n = int(total), desc, unit, 0
        self._t0, self._next = time.perf_counter(), 0.1

    def update(self, n: int = 1) -> None:
        self.n += n
        if self.total and self.n / self.total >= self._next - 1e-12:
            self._say()
            while self._next <= self.n / self.total + 1e-12:
                self._next += 0.1

    def _say(self) -> None:
        import sys
        import time

        pct = 100.0 * self.n / self.total if self.total else 100.0
        elapsed = time.perf_counter() - self._t0
        print(
            f"{self.desc}: {self.n}/{self.total} {self.unit} ({pct:.0f} %), {elapsed:.0f} s",
            file=sys.stderr,
            flush=True,
        )

    def close(self) -> None:
        if self.total and self.n < self.total:
            self._say()


#: Seconds between a worker's checks that its parent is alive.
PARENT_POLL_S = 0.5


def end_with_parent(parent: int | None = None) -> None:
    """Start a daemon thread that ends this process when ``parent`` (default: the current parent)
    is gone: a killed command does not leave its workers running (the process pool's initializer)."""
    import threading
    import time

    parent = os.getppid() if parent is None else parent

    def watch() -> None:
        while True:
            time.sleep(PARENT_POLL_S)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="dfmpc-parent-watch", daemon=True).start()


@dataclass(frozen=True)
class Workers:
    """Where tasks run: ``jobs`` at a time, in local processes (``backend="process"``) or on Ray, on
    an existing cluster at ``address`` (or ``RAY_ADDRESS``), else a local one with ``jobs`` CPUs."""

    jobs: int = 1
    backend: str = "process"
    address: str | None = None


def run_tasks(
    tasks: list,
    fn: Callable[[Any], Any],
    workers: Workers | None = None,
    fresh: bool = False,
    desc: str = "tasks",
    unit: str = "task",
    progress: bool = True,
) -> Iterable[Any]:
    """``fn(task)`` for every task on ``workers`` (default: one local job), yielded as they finish.
    Without ``fresh``, ``jobs=1`` runs in this process."""
    workers = workers or Workers()
    if not tasks:
        return
    bar = progress_bar(len(tasks), desc, unit, progress)
    try:
        if workers.backend == "ray":
            yield from _ray(tasks, fn, workers.jobs, workers.address, fresh, bar)
        elif workers.jobs == 1 and not fresh:
            for t in tasks:
                yield fn(t)
                bar.update(1)
        else:
            yield from _processes(tasks, fn, workers.jobs, fresh, bar)
    finally:
        bar.close()


def _processes(tasks: list, fn: Callable[[Any], Any], jobs: int, fresh: bool, bar: Any) -> Iterable[Any]:
    """The tasks in a pool of ``jobs`` spawned processes (with ``fresh``, a new one per task, with
    :data:`WORKER_ENV`; this process's environment is put back afterwards)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    saved = {k: os.environ.get(k) for k in WORKER_ENV}
    if fresh:
        os.environ.update(WORKER_ENV)  # inherited by the spawned workers before they import numpy
    try:
        with ProcessPoolExecutor(
            max_workers=jobs,
            mp_context=mp.get_context("spawn"),
            max_tasks_per_child=1 if fresh else None,
            initializer=end_with_parent,
            initargs=(os.getpid(),),
        ) as pool:
            futures = [pool.submit(fn, t) for t in tasks]
            for fut in as_completed(futures):
                yield fut.result()
                bar.update(1)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _ray(tasks: list, fn: Callable[[Any], Any], jobs: int, address: str | None, fresh: bool, bar: Any) -> Iterable[Any]:
    try:
        import ray
    except ImportError:
        raise ValidationError("--backend", "ray installed (pip install -e '.[ray]')", "ray is not installed") from None
    address = address or os.environ.get("RAY_ADDRESS")
    started = not ray.is_initialized()
    if started:
        if address:  # an existing cluster (ray start --head): its CPUs, not --jobs
            ray.init(address=address, ignore_reinit_error=True, log_to_driver=False)
        else:
            ray.init(num_cpus=jobs, ignore_reinit_error=True, log_to_driver=False, include_dashboard=False)
    try:
        options: dict[str, Any] = {"num_cpus": 1}
        if fresh:  # a new worker process per task, as with the process backend
            options.update(max_calls=1, runtime_env={"env_vars": dict(WORKER_ENV)})
        remote = ray.remote(**options)(fn)
        pending = [remote.remote(t) for t in tasks]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                yield ray.get(ref)
                bar.update(1)
    finally:
        if started:
            ray.shutdown()

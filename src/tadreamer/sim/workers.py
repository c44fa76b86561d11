"""Simulated candidates rendered in worker processes, so a round's renders use every core.

The sim video backend awaits :func:`render_candidate_in_worker` for each candidate of a round.
Rendering is numpy work on small arrays that holds the GIL most of the time, so threads overlap
little; processes do. Each worker runs :func:`tadreamer.sim.sidecar.render_candidate` exactly as
the caller would (same code, same array shapes, same encoder settings), and writes the MP4 and
its sidecar itself, atomically: the bytes do not depend on which process rendered a candidate or
in which order the candidates finished (``docs/determinism.md``).

How many workers: ``TADREAMER_SIM_WORKERS`` when set (``1``: render in a thread of this process,
no pool), else the CPUs this process may run on, at most :data:`MAX_WORKERS`. The pool starts on
first use and lives as long as the process; its workers come from a ``forkserver`` that has
already imported the simulator (a fork of a clean process: cheap, and safe although the caller
has threads), and they ignore Ctrl-C, which the caller handles. As with any program that
starts processes this way, a script calling the library must guard its entry point with
``if __name__ == "__main__":`` (the ``tadreamer`` command and ``python -m tadreamer`` do).
"""

from __future__ import annotations

import asyncio
import multiprocessing
import os
import signal
import threading
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

from tadreamer.errors import ConfigError, TadreamerError
from tadreamer.sim.sidecar import CandidateSpec, render_candidate

__all__ = ["MAX_WORKERS", "WORKERS_ENV", "render_candidate_in_worker", "render_workers", "warm_up"]

#: Environment variable setting the number of render processes (1: none, render in a thread).
WORKERS_ENV = "TADREAMER_SIM_WORKERS"
#: Default upper bound on the workers (a round has five candidates by default).
MAX_WORKERS = 4

#: What the forkserver imports once, so that each worker starts rendering at once (``av``: the
#: encoder, imported lazily by :mod:`tadreamer.io.video`; a missing one is skipped).
_PRELOAD = ["tadreamer.sim.sidecar", "tadreamer.io.video", "av"]

_lock = threading.Lock()
_pool: ProcessPoolExecutor | None = None
_pool_size = 0


def render_workers() -> int:
    """The number of render processes to use (see the module docstring)."""
    raw = os.environ.get(WORKERS_ENV, "").strip()
    if raw:
        try:
            n = int(raw)
        except ValueError:
            n = 0
        if n < 1:
            raise ConfigError(f"{WORKERS_ENV} must be a positive integer, but got {raw!r}")
        return n
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return max(1, min(MAX_WORKERS, cores))


async def render_candidate_in_worker(spec: CandidateSpec, video_path: Path) -> None:
    """Render ``spec``'s MP4 at ``video_path`` and its sidecar, in a worker process when there
    are several workers (else in a thread); nothing but the files comes back."""
    workers = render_workers()
    if workers == 1:
        await asyncio.to_thread(_render, spec, str(video_path))
        return
    pool = _get_pool(workers)
    try:
        await asyncio.get_running_loop().run_in_executor(pool, _render, spec, str(video_path))
    except BrokenProcessPool:
        _drop_pool(pool)
        raise TadreamerError(
            f"a sim render worker process died while rendering {video_path.name} (out of memory, or a "
            "script without `if __name__ == '__main__':` around its entry point, which every worker "
            f"re-imports; set {WORKERS_ENV}=1 to render in this process)"
        ) from None


def warm_up() -> None:
    """Start the workers now, without waiting for them: their start (the forkserver's imports)
    then overlaps with the caller's own work before the first round (the demo's observation)."""
    workers = render_workers()
    if workers > 1:
        pool = _get_pool(workers)
        for _ in range(workers):
            pool.submit(_ready)


def _ready() -> None:
    """Nothing: a task whose only effect is that a worker exists."""


def _render(spec: CandidateSpec, video_path: str) -> None:
    render_candidate(spec, Path(video_path))


def _get_pool(workers: int) -> ProcessPoolExecutor:
    global _pool, _pool_size
    with _lock:
        if _pool is None or _pool_size != workers:
            if _pool is not None:
                _pool.shutdown(wait=False, cancel_futures=True)
            methods = multiprocessing.get_all_start_methods()
            context = multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")
            if context.get_start_method() == "forkserver":
                context.set_forkserver_preload(_PRELOAD)
            _pool = ProcessPoolExecutor(workers, mp_context=context, initializer=_ignore_interrupts)
            _pool_size = workers
        return _pool


def _drop_pool(pool: ProcessPoolExecutor) -> None:
    global _pool
    with _lock:
        if _pool is pool:
            _pool = None
    pool.shutdown(wait=False, cancel_futures=True)


def _ignore_interrupts() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)

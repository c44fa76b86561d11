"""Candidates rendered in worker processes: the same bytes as in this process, whatever the number
of workers or the order they finish in, and a clear error for a bad worker count."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest

from tadreamer.backends.video.sim import SimVideoGenerator
from tadreamer.errors import ConfigError
from tadreamer.imagine.protocols import VideoRequest
from tadreamer.sim.camera import CameraConfig
from tadreamer.sim.imagination import Failure, ImaginationConfig
from tadreamer.sim.sidecar import CandidateSpec, render_candidate, sidecar_path
from tadreamer.sim.workers import WORKERS_ENV, render_candidate_in_worker, render_workers

SMALL = ImaginationConfig(camera=CameraConfig(40, 30), fps=4.0)
SPECS = [
    CandidateSpec("red-box-2", seed=3, failures=((Failure.MOVING_OBJECT, None),), config=SMALL),
    CandidateSpec("kfc", seed=4, failures=((Failure.NEW_ACTOR, None),), config=SMALL),
    CandidateSpec("slope", seed=5, config=SMALL),
    CandidateSpec("square", seed=6, failures=((Failure.SCENE_CUT, None),), config=SMALL),
]


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_workers_write_the_bytes_this_process_writes(tmp_path, monkeypatch):
    here, there = tmp_path / "here", tmp_path / "there"
    here.mkdir()
    there.mkdir()
    for k, spec in enumerate(SPECS):
        render_candidate(spec, here / f"candidate-{k}.mp4")
    monkeypatch.setenv(WORKERS_ENV, "2")

    async def round_() -> None:  # all at once: they finish in whatever order the workers allow
        await asyncio.gather(
            *(render_candidate_in_worker(s, there / f"candidate-{k}.mp4") for k, s in enumerate(SPECS))
        )

    asyncio.run(round_())
    assert _files(there) == _files(here)
    assert all(sidecar_path(there / f"candidate-{k}.mp4").is_file() for k in range(len(SPECS)))


@pytest.mark.parametrize("workers", ["1", "3"])
def test_the_backend_gives_the_same_candidate_with_any_number_of_workers(tmp_path, monkeypatch, workers):
    monkeypatch.setenv(WORKERS_ENV, "1")
    gen = SimVideoGenerator("red-box-2", config=SMALL)
    request = VideoRequest(first_frame=Path("unused.png"), prompt="Route: forward.", seed=11)
    reference = tmp_path / "reference.mp4"
    asyncio.run(gen.generate(request, reference, tmp_path / "state-a"))
    monkeypatch.setenv(WORKERS_ENV, workers)
    out = tmp_path / "candidate.mp4"
    asyncio.run(gen.generate(request, out, tmp_path / "state-b"))
    assert out.read_bytes() == reference.read_bytes()


def test_the_worker_count_comes_from_the_environment_or_the_cpus(monkeypatch):
    monkeypatch.setenv(WORKERS_ENV, "3")
    assert render_workers() == 3
    monkeypatch.delenv(WORKERS_ENV)
    assert 1 <= render_workers() <= 4
    for bad in ("0", "-2", "two"):
        monkeypatch.setenv(WORKERS_ENV, bad)
        with pytest.raises(ConfigError, match=f"{WORKERS_ENV} must be a positive integer, but got '{bad}'"):
            render_workers()


def test_warm_up_starts_the_pool_only_when_there_are_workers(monkeypatch):
    from tadreamer.sim import workers

    monkeypatch.setattr(workers, "_pool", None)
    monkeypatch.setenv(WORKERS_ENV, "1")
    workers.warm_up()
    assert workers._pool is None  # one worker: renders stay in this process
    monkeypatch.setenv(WORKERS_ENV, "2")
    workers.warm_up()
    assert workers._pool is not None and workers._pool_size == 2
    workers._pool.shutdown(wait=True)

"""Shared fixtures. Tests build their own data (seeded) or read ../shared/data through ``shared_data``.

The sample data (public scans, see shared/data/README.md) lives beside the repository, not in it.
Where it is missing, the tests that need it skip, and the session ends with a banner saying so;
with ``TADREAMER_REQUIRE_SHARED_DATA=1`` (as ``.ci/run`` sets) they fail instead, so a CI
machine without the data cannot pass by skipping them.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

# Property tests draw the same examples on every run and machine (tests are deterministic);
# a failure found once is a failure every time, not a flake that a rerun hides.
settings.register_profile("tadreamer", derandomize=True, print_blob=True)
settings.load_profile("tadreamer")

#: Public sample data shipped beside the repository (see shared/data/README.md).
SHARED_DATA = Path(
    os.environ.get("TADREAMER_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data")
)
#: Set to 1 to turn a missing SHARED_DATA into failures (CI does).
REQUIRE_ENV = "TADREAMER_REQUIRE_SHARED_DATA"

_missing_data_key = pytest.StashKey[list[str]]()


def _required() -> bool:
    return os.environ.get(REQUIRE_ENV, "").strip().lower() in {"1", "true", "yes", "on"}


def _missing_message() -> str:
    where = (
        "the folder named by TADREAMER_SHARED_DATA"
        if "TADREAMER_SHARED_DATA" in os.environ
        else "shared/data beside the repository checkout; TADREAMER_SHARED_DATA=DIR points elsewhere"
    )
    return f"shared sample data not found at {SHARED_DATA} ({where})"


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture
def shared_data(request: pytest.FixtureRequest) -> Path:
    """The sample-data folder; skips (locally) or fails (``TADREAMER_REQUIRE_SHARED_DATA=1``) without it."""
    if not SHARED_DATA.is_dir():
        if _required():
            pytest.fail(f"{_missing_message()} ({REQUIRE_ENV}=1 makes this a failure)", pytrace=False)
        request.config.stash.setdefault(_missing_data_key, []).append(request.node.nodeid)
        pytest.skip(f"{_missing_message()}; {REQUIRE_ENV}=1 turns this skip into a failure")
    return SHARED_DATA


REQUIRE_RAY_ENV = "TADREAMER_REQUIRE_RAY"
NO_RAY = "the [ray] extra is not installed (pip install 'tadreamer[ray]'): the Ray tests skip"


@pytest.fixture(scope="session")
def require_ray() -> None:
    """Ray tests skip without the [ray] extra, or fail with ``TADREAMER_REQUIRE_RAY=1`` (CI)."""
    from tadreamer.experiments.executor import ray_available

    if not ray_available():
        if os.environ.get(REQUIRE_RAY_ENV, "").strip() == "1":
            pytest.fail(f"{NO_RAY}; {REQUIRE_RAY_ENV}=1 makes this a failure", pytrace=False)
        pytest.skip(NO_RAY)


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter, config: pytest.Config) -> None:
    """Say loudly, at the end of the run, that tests were skipped for want of the sample data."""
    skipped = config.stash.get(_missing_data_key, [])
    if skipped:
        terminalreporter.section("shared sample data missing", sep="!", yellow=True, bold=True)
        terminalreporter.line(f"{len(skipped)} test(s) skipped: {_missing_message()}.", yellow=True)
        terminalreporter.line(f"CI sets {REQUIRE_ENV}=1, which makes them fail.", yellow=True)

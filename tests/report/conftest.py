"""A tiny finished sim run for the report tests, and the headless browser they open it in.

The browser is Debian's ``chromium`` with ``chromium-driver`` (``.ci/run`` installs them with
apt), driven by Selenium from the ``[test]`` extra. Where no browser can be had the browser test
is skipped, and the session ends with a banner saying so; with ``TADREAMER_REQUIRE_BROWSER=1``
(``.ci/run`` sets it once the install succeeded) it fails instead.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from types import SimpleNamespace

import pytest

REQUIRE_ENV = "TADREAMER_REQUIRE_BROWSER"
BROWSERS = ("chromium", "chromium-browser", "google-chrome")
_skipped = pytest.StashKey[list[str]]()


@pytest.fixture(scope="session")
def finished_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny run of the sim pipeline (48×36 camera, 2 candidates) with its report, judged against
    the scenario's truth as the CLI does."""
    from tadreamer.experiments.demo import demo_config
    from tadreamer.experiments.verdict import sim_judge
    from tadreamer.pipeline import run_pipeline
    from tadreamer.sim.camera import CameraConfig
    from tadreamer.sim.observation import ObservationConfig, write_observation
    from tadreamer.sim.scenarios import get_scenario
    from tadreamer.sim.tof import ToFConfig

    root = tmp_path_factory.mktemp("report")
    source = root / "source"
    config = ObservationConfig(camera=CameraConfig(48, 36), tof=ToFConfig(width=64, height=48), frames=2)
    write_observation(get_scenario("notice"), source, config=config)
    camera = {"width": 48, "height": 36, "hfov_deg": 80.0, "fps": 4.0}
    config = demo_config("notice", source, root / "run", camera=camera, **{"imagine.candidates": 2})
    run_pipeline(config, judge=sim_judge(source))
    return root / "run"


def _required() -> bool:
    return os.environ.get(REQUIRE_ENV, "").strip().lower() in {"1", "true", "yes", "on"}


@pytest.fixture
def browser(request: pytest.FixtureRequest, tmp_path: Path):
    """A headless Chromium (Selenium WebDriver) with a fresh profile and the console log on."""
    binary = next((shutil.which(b) for b in BROWSERS if shutil.which(b)), None)
    driver_path = shutil.which("chromedriver")
    problem = None
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        problem = "the selenium package is not installed (pip install 'tadreamer[test]')"
    if problem is None and (binary is None or driver_path is None):
        problem = "no Chromium and chromedriver on PATH (apt-get install -y chromium chromium-driver)"
    if problem is not None:
        if _required():
            pytest.fail(f"{problem}; {REQUIRE_ENV}=1 makes this a failure", pytrace=False)
        request.config.stash.setdefault(_skipped, []).append(request.node.nodeid)
        pytest.skip(f"NO BROWSER: {problem}; the report was not checked in a browser")
    options = webdriver.ChromeOptions()
    options.binary_location = binary
    for flag in (
        "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}",
        "--window-size=1280,2000",
    ):  # fmt: skip
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(options=options, service=Service(driver_path))
    try:
        yield SimpleNamespace(driver=driver, binary=binary)
    finally:
        driver.quit()


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter, config: pytest.Config) -> None:
    """Say loudly that the report was not checked in a browser."""
    skipped = config.stash.get(_skipped, [])
    if skipped:
        terminalreporter.section("no headless browser", sep="!", yellow=True, bold=True)
        terminalreporter.line(
            f"{len(skipped)} report test(s) skipped: install chromium and chromium-driver "
            f"(.ci/run does); {REQUIRE_ENV}=1 turns the skip into a failure.",
            yellow=True,
        )

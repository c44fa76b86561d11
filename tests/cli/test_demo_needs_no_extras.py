"""`make demo` installs only the base dependencies: the demo's whole path imports none of the
extras, the closed loop's (`tadreamer demo`: the simulated world, the mission, the judge, the
report) and the one-shot pipeline's (`--loop open`: a simulated observation, every stage with the
sim backends, the judge, the report)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
#: What `make test` adds and `make demo` does not install (pyproject's extras).
EXTRAS = ("torch", "ray", "depth_anything_3", "diffusers", "transformers", "moge", "open3d", "rerun",
          "pymavlink", "selenium", "pytest", "hypothesis")  # fmt: skip

BLOCKER = """
import importlib.abc, sys
BLOCKED = set(sys.argv[1].split(","))
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {name!r} (blocked: not in `make demo`)")
        return None
sys.meta_path.insert(0, Block())
for name in list(sys.modules):
    if name.split(".")[0] in BLOCKED:
        del sys.modules[name]
from pathlib import Path
root = Path(sys.argv[2])
"""
SCRIPT = (
    BLOCKER
    + """
from tadreamer.experiments.demo import demo_config
from tadreamer.experiments.verdict import sim_judge
from tadreamer.pipeline import run_pipeline
from tadreamer.sim.camera import CameraConfig
from tadreamer.sim.observation import ObservationConfig, write_observation
from tadreamer.sim.scenarios import get_scenario
from tadreamer.sim.tof import ToFConfig
config = ObservationConfig(camera=CameraConfig(48, 36), tof=ToFConfig(width=64, height=48), frames=2)
write_observation(get_scenario("notice"), root / "source", config=config)
camera = {"width": 48, "height": 36, "hfov_deg": 80.0, "fps": 4.0}
run = demo_config("notice", root / "source", root / "run", camera=camera, **{"imagine.candidates": 2})
result = run_pipeline(run, judge=sim_judge(root / "source"))
assert result.report is not None and result.verdict and "reached" in result.verdict
print("demo path ok without", sorted(BLOCKED))
"""
)


CLOSED = (
    BLOCKER
    + """
import json
import tadreamer.mission
real = tadreamer.mission.MissionConfig
tadreamer.mission.MissionConfig = lambda: real(max_iterations=2)  # the path, not the whole mission
from tadreamer.cli.demo_closed import closed_demo
closed_demo("red-box-1", root / "closed", seed=0, quiet=True, show_config=False)
summary = json.loads((root / "closed" / "mission" / "summary.json").read_text())
assert (root / "closed" / "report.html").is_file() and summary["judge"] and summary["iterations"] == 2
print("demo path ok without", sorted(BLOCKED))
"""
)


@pytest.mark.parametrize("script", [CLOSED, SCRIPT], ids=["closed", "open"])
def test_the_demo_path_imports_none_of_the_extras(tmp_path, script):
    run = subprocess.run(
        [sys.executable, "-c", script, ",".join(EXTRAS), str(tmp_path)],
        env={"PYTHONPATH": str(ROOT / "src"), "PATH": "/usr/bin:/bin", "HOME": str(tmp_path),
             "TADREAMER_CACHE_DIR": str(tmp_path / "cache")},
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr[-3000:]
    assert "demo path ok" in run.stdout

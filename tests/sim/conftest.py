"""Small worlds and cameras for the simulation tests (fast: tiny images, few primitives)."""

from __future__ import annotations

import pytest

from tadreamer.sim.camera import CameraConfig
from tadreamer.sim.imagination import ImaginationConfig


@pytest.fixture
def small_camera() -> CameraConfig:
    return CameraConfig(width=64, height=48, hfov_deg=80.0)


@pytest.fixture
def small_imagination(small_camera: CameraConfig) -> ImaginationConfig:
    return ImaginationConfig(camera=small_camera, fps=4.0)

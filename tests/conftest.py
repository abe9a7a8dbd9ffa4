"""Shared fixtures: the scenes the tests set up."""

from __future__ import annotations

import pytest

from vsp.camera import CameraIntrinsics
from vsp.scenario import Scenario, load_scenario
from vsp.scenarios import resolve


@pytest.fixture
def vga() -> CameraIntrinsics:
    return CameraIntrinsics(640, 480, 600.0, 600.0, 320.0, 240.0)


@pytest.fixture
def default_scenario() -> Scenario:
    return load_scenario(resolve("default"))

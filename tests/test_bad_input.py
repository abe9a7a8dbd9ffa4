"""Bad inputs get a Python exception with a message naming the problem, never a crash."""

from __future__ import annotations

import numpy as np
import pytest

import vsp
from vsp.scenario import ScenarioError, loads_scenario
from vsp.scenarios import resolve


@pytest.mark.parametrize(
    "image, exc, words",
    [
        (np.zeros((48, 64), np.float32), TypeError, "uint8"),
        (np.zeros((48, 64), np.uint16), TypeError, "uint8"),
        (np.zeros((48, 64, 3), np.uint8), ValueError, "2-D"),
        (np.zeros(64, np.uint8), ValueError, "2-D"),
        (np.zeros((0, 64), np.uint8), ValueError, "empty"),
        (np.zeros((48, 128), np.uint8)[:, ::2], ValueError, "contiguous"),
        (np.asfortranarray(np.zeros((48, 64), np.uint8)), ValueError, "contiguous"),
        ([[0, 1], [2, 3]], TypeError, "numpy"),
        (None, TypeError, "numpy"),
    ],
)
def test_detector_rejects_images_it_cannot_read(image, exc, words):
    with pytest.raises(exc, match=words):
        vsp.AprilTagDetector().detect(image)


def test_detector_rejects_unknown_family_and_bad_settings():
    with pytest.raises(ValueError, match="family"):
        vsp.AprilTagDetector(family="tag99h1")
    with pytest.raises(ValueError, match="quad_decimate"):
        vsp.AprilTagDetector(quad_decimate=0.5)
    with pytest.raises(ValueError, match="threads"):
        vsp.AprilTagDetector(threads=0)


def test_pose_estimation_rejects_degenerate_input():
    obj = np.array([[-1, 1, 0], [1, 1, 0], [1, -1, 0], [-1, -1, 0]], float) * 0.05
    img = np.array([[300, 260], [340, 260], [340, 220], [300, 220]], float)
    with pytest.raises(ValueError, match="at least 4"):
        vsp.estimate_pose(obj[:3], img[:3], 600, 600, 320, 240)
    with pytest.raises(ValueError, match="differ in length"):
        vsp.estimate_pose(obj, np.vstack([img, img[:1]]), 600, 600, 320, 240)
    bad = img.copy()
    bad[1, 0] = np.nan
    with pytest.raises(ValueError, match="not finite"):
        vsp.estimate_pose(obj, bad, 600, 600, 320, 240)
    with pytest.raises(ValueError, match="shape"):
        vsp.estimate_pose(obj[:, :2], img, 600, 600, 320, 240)
    with pytest.raises(ValueError, match="px"):
        vsp.estimate_pose(obj, img, -600, 600, 320, 240)


def _default_text() -> str:
    return resolve("default").read_text()


@pytest.mark.parametrize(
    "edit, key",
    [
        (lambda t: t.replace('name = "default"\n', ""), "name: missing key"),
        (lambda t: t.replace("px = 600.0\n", ""), "camera.px: missing key"),
        (lambda t: t + "\nspeed = 3\n", "speed: unknown key"),
        (lambda t: t.replace("px = 600.0", "px = 600.0\nfocal = 1"), "camera.focal: unknown key"),
        (lambda t: t.replace("gain = 0.8", "gain = nan"), "gain: must be finite"),
        (lambda t: t.replace("size = 0.16", "size = -0.1"), "target.tags[0].size: must be > 0"),
        (lambda t: t.replace("size = 0.16", "size = 0"), "target.tags[0].size: must be > 0"),
        (lambda t: t.replace("width = 640", "width = 640.5"), "camera.width: must be an integer"),
        (lambda t: t.replace('law = "ibvs"', 'law = "magic"'), "law: must be one of"),
        (lambda t: t.replace('family = "tag36h11"', 'family = "tag99h1"'), "target.family"),
        (lambda t: t.replace("t = [0.0, 0.0, 0.5]", "t = [0.0, 0.0, -0.5]"), "pose.desired: the target is behind"),
        (lambda t: t.replace("t = [0.0, 0.0, 0.5]", "t = [2.0, 0.0, 0.5]"), "pose.desired: the target is outside"),
        (lambda t: t.replace("rate_hz = 30.0", 'rate_hz = "fast"'), "camera.rate_hz: must be a number"),
        (lambda t: t.replace("center = [0.0, 0.0, 0.0]", "center = [0.0, 0.0]"), "center: must have 3"),
        (lambda t: t.replace("[camera]", "[camera"), "not valid TOML"),
    ],
)
def test_bad_scenarios_are_rejected_with_a_message_naming_the_key(edit, key):
    with pytest.raises(ScenarioError) as info:
        loads_scenario(edit(_default_text()), source="s.toml")
    assert key in str(info.value)
    assert str(info.value).startswith("s.toml: ")


def test_overlapping_tags_are_rejected():
    text = _default_text().replace(
        "tags = [{ id = 0, size = 0.16, center = [0.0, 0.0, 0.0] }]",
        "tags = [{ id = 0, size = 0.1, center = [0.0, 0.0, 0.0] }, { id = 1, size = 0.1, center = [0.05, 0.0, 0.0] }]",
    )
    with pytest.raises(ScenarioError, match="overlaps"):
        loads_scenario(text)

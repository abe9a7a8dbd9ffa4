"""Will the run fit in memory? An estimate of what a run allocates, checked before it starts.

A rendered run holds, per frame: the frame itself, the supersampled render buffer (``supersample**2`` bytes per
pixel where the target is: the whole image at worst), the area resize, the noise (two float64 images when
``errors.image_noise_std`` > 0), the AprilTag detector's working images (grey copy, threshold, segmentation labels)
and the recording queue (frames waiting, each copied once when serialized). Beyond what the machine can give (the
address-space limit ``RLIMIT_AS`` less what the process already maps, and the memory available), the run is refused
with one line, instead of dying from a signal inside the native detector.
"""

from __future__ import annotations

import logging
import os
import resource
from dataclasses import dataclass

from vsp.scenario import Scenario

log = logging.getLogger(__name__)

# Bytes per image pixel, by what holds them (upper bounds from the code: see the module docstring).
_FRAME = 1.0  # the frame (uint8)
_RESIZE = 1.0  # cv2.resize's output and blur's copy
_NOISE = 16.0  # frame + normal(...) in float64, then the clipped copy
_DETECTOR = 12.0  # ViSP/AprilTag: grey copy, threshold image, union-find labels (4 bytes), gradient clusters
_SERIALIZE = 2.0  # encode_mono8 joins the pixels once; zstd compresses a copy
_SLACK = 64 << 20  # interpreter, modules and small buffers beyond what is already mapped


class InsufficientMemory(ValueError):
    """The run would not fit; the message says how much it needs and how much there is."""


@dataclass(frozen=True)
class Estimate:
    """Bytes a run needs at its peak, and what makes them up."""

    total: int
    parts: dict[str, int]


def estimate(
    scenario: Scenario, supersample: int = 4, queue_bytes: int = 256 << 20, queue_frames: int = 256
) -> Estimate:
    """What a run of ``scenario`` allocates at most (rendered or from a camera; ideal runs hold no image)."""
    if scenario.features != "rendered":
        return Estimate(_SLACK, {"other": _SLACK})
    pixels = scenario.camera.width * scenario.camera.height
    decimate = max(1.0, scenario.tracker.quad_decimate)
    parts = {
        "frame buffers": int(pixels * (_FRAME + _RESIZE)),
        "supersampled render": int(pixels * supersample**2),
        "noise": int(pixels * _NOISE) if scenario.errors.image_noise_std > 0 else 0,
        "detector": int(pixels * (2.0 + (_DETECTOR - 2.0) / decimate**2)),
        "recording queue": int(min(queue_bytes + pixels, queue_frames * pixels) + pixels * _SERIALIZE),
        "other": _SLACK,
    }
    return Estimate(sum(parts.values()), parts)


def available() -> tuple[int | None, str]:
    """Bytes the process can still allocate (None: no limit known), and what limits it."""
    limits: list[tuple[int, str]] = []
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        limits.append((soft - _mapped_bytes(), f"address-space limit {_gb(soft)}"))
    meminfo = _meminfo()
    if "MemAvailable" in meminfo:
        free = meminfo["MemAvailable"] + meminfo.get("SwapFree", 0)
        limits.append((free, f"{_gb(free)} of memory available"))
    if not limits:
        return None, "no limit known"
    n, why = min(limits)
    return max(n, 0), why


def check_fits(
    scenario: Scenario, supersample: int = 4, queue_bytes: int = 256 << 20, queue_frames: int = 256
) -> None:
    """Raise :class:`InsufficientMemory` when the run cannot fit (before anything large is allocated)."""
    need = estimate(scenario, supersample, queue_bytes, queue_frames)
    have, why = available()
    log.debug("memory: the run needs about %s (%s); %s", _gb(need.total), need.parts, why)
    if have is not None and need.total > have:
        largest = sorted(((v, k) for k, v in need.parts.items() if v), reverse=True)[:3]
        cam = scenario.camera
        raise InsufficientMemory(
            f"camera.width, camera.height: a {cam.width} x {cam.height} {scenario.features} run needs about "
            f"{_gb(need.total)} ({', '.join(f'{k} {_gb(v)}' for v, k in largest)}), more than fits here "
            f"({_gb(have)}: {why}); use a smaller image"
        )


def _gb(n: float) -> str:
    return f"{n / 1e9:.1f} GB" if n >= 1e8 else f"{n / 1e6:.0f} MB"


def _mapped_bytes() -> int:
    """The process's address space in use (what RLIMIT_AS counts)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


def _meminfo() -> dict[str, int]:
    out: dict[str, int] = {}
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                key, _, rest = line.partition(":")
                fields = rest.split()
                if fields and fields[0].isdigit():
                    out[key] = int(fields[0]) * 1024
    except OSError:
        pass
    return out

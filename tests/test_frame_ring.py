"""The shared-memory frame ring: whole frames only, slots held until released, across real processes."""

from __future__ import annotations

import multiprocessing as mp
import time
from typing import Any

import numpy as np
import pytest

from vsp.ipc.ring import FrameRing, RingSpec, slots_for_queue


def _write_patterns(spec: RingSpec, seconds: float, out: "mp.Queue[int]") -> None:
    """Producer: fill each frame with one grey level (its index mod 251) as fast as possible."""
    ring = FrameRing.attach(spec)
    end = time.perf_counter() + seconds
    index = 0
    while time.perf_counter() < end:
        k = ring.begin_write()
        if k is None:
            continue
        ring.pixels(k).fill(index % 251)
        ring.publish(k, index, index * 1e-3, time.perf_counter())
        index += 1
    ring.end_of_stream()
    out.put(index)
    ring.close()


def _read_checking(spec: RingSpec, out: "mp.Queue[tuple[int, int, int]]", ready: Any) -> None:
    """Consumer: take the newest frame again and again; count frames whose pixels are not all their own level."""
    ring = FrameRing.attach(spec)
    ready.set()
    seen = torn = 0
    last = 0
    while not ring.ended or ring.latest_generation() > last:
        frame = ring.claim_latest(last)
        if frame is None:
            continue
        assert frame.image is not None
        level = frame.index % 251
        lo, hi = int(frame.image.min()), int(frame.image.max())
        if not ring.valid(frame.slot, frame.gen) or lo != level or hi != level:
            torn += 1
        seen += 1
        last = frame.gen
        ring.release(frame.slot, frame.gen)
    out.put((seen, torn, last))
    ring.close()


def test_a_reader_never_sees_a_torn_frame_while_a_writer_fills_patterns_at_full_speed() -> None:
    ring = FrameRing.create(3, 320, 240)
    ctx = mp.get_context("spawn")
    written: mp.Queue[int] = ctx.Queue()
    read: mp.Queue[tuple[int, int, int]] = ctx.Queue()
    try:
        ready = ctx.Event()
        reader = ctx.Process(target=_read_checking, args=(ring.spec, read, ready))
        writer = ctx.Process(target=_write_patterns, args=(ring.spec, 1.5, written))
        reader.start()
        assert ready.wait(120)  # the reader runs before the writer starts (a loaded machine starts processes slowly)
        writer.start()
        n_written = written.get(timeout=60)
        seen, torn, last = read.get(timeout=60)
        writer.join(10)
        reader.join(10)
    finally:
        ring.unlink()
        ring.close()
    assert n_written > 100  # the writer really ran at speed
    assert seen > 20
    assert torn == 0
    assert last == n_written  # the reader ended on the newest frame


def test_the_producer_never_writes_a_held_slot_and_skips_when_every_slot_is_held() -> None:
    ring = FrameRing.create(3, 8, 4)
    try:
        first = ring.write(0, 0.0, 0.0, np.full((4, 8), 7, np.uint8))
        assert first is not None
        held = ring.claim_latest()
        assert held is not None and held.index == 0
        # Two more frames fit (the held slot is left alone); a third finds the newest and the held slots taken
        # and one free slot, and so on: the held frame is never overwritten.
        for j in range(1, 10):
            assert ring.write(j, j * 0.1, 0.0, np.full((4, 8), j, np.uint8)) is not None
            assert ring.valid(held.slot, held.gen)
            assert held.image is not None and int(held.image.max()) == 7
        second = ring.claim_latest(held.gen)
        assert second is not None and second.index == 9
        # Now two slots are held and the third holds... nothing free but one: the one that is not the newest.
        assert ring.write(10, 1.0, 0.0, np.full((4, 8), 10, np.uint8)) is not None
        assert ring.write(11, 1.1, 0.0, np.full((4, 8), 11, np.uint8)) is None  # only the newest is left
        assert ring.skipped == 1
        ring.release_recorded(held.slot, held.gen)  # the recorder has serialized the first frame
        assert ring.write(11, 1.1, 0.0, np.full((4, 8), 11, np.uint8)) is not None
        assert ring.recorded == 1
    finally:
        ring.unlink()
        ring.close()


def test_the_ring_carries_the_capture_time_and_the_ground_truth_pose() -> None:
    ring = FrameRing.create(4, 2, 2)
    try:
        cMo = np.eye(4)
        cMo[:3, 3] = (0.1, -0.2, 0.9)
        ring.write(5, 0.25, 123.5, np.zeros((2, 2), np.uint8), cMo=cMo)
        frame = ring.claim_latest()
        assert frame is not None
        assert (frame.index, frame.t, frame.capture_wall) == (5, 0.25, 123.5)
        assert frame.cMo is not None and np.array_equal(frame.cMo, cMo) and frame.wMc is None
        assert frame.available_wall >= frame.capture_wall
        assert ring.claim_latest(frame.gen) is None  # nothing newer
    finally:
        ring.unlink()
        ring.close()


def test_attaching_to_a_ring_whose_name_is_gone_says_so() -> None:
    ring = FrameRing.create(2, 2, 2)
    spec = ring.spec
    ring.unlink()
    ring.close()
    with pytest.raises(FileNotFoundError, match="does not exist"):
        FrameRing.attach(spec)


def test_the_ring_size_follows_the_recording_queue_bound() -> None:
    assert slots_for_queue(256) == 259
    assert slots_for_queue(256, frame_bytes=2_073_600, queue_bytes=256 << 20) == 129 + 3

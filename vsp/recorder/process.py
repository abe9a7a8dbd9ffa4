"""The recorder as its own process: messages built, compressed and written to MCAP off the controller's interpreter.

The controller keeps a :class:`RecorderProcess`; the process (:func:`run_recorder`) owns the one
:class:`~vsp.recorder.Recorder` of the run. Per-frame records (:class:`~vsp.recorder.frame_record.FrameRecord`,
pickled, about a kilobyte) go through a pipe; the pixels stay in a shared frame ring
(:class:`~vsp.ipc.ring.FrameRing`): the world's ring, where the controller's frame is held until the recorder has
serialized it and released its slot, or the controller's own recording ring, into which it copies the frames of
sources that are not a ring (a video file, a camera, the in-process renderer).

Backpressure is counted, never silent: at most ``queue_frames`` frames are in flight (handed over, not yet
released); when the recorder is that far behind, :meth:`RecorderProcess.wait_for_room` says so and the driver
waits (batch) or ends the run with status ``recorder_behind`` (paced). Failures: when the controller disappears
(the pipe closes, or the parent process is gone), the recorder writes every frame it received and closes a valid
file; when the recorder dies, :attr:`RecorderProcess.failure` says how, and the driver stops the robot.

Live view: ``sinks`` names functions (``"package.module:function"``) the recorder process calls once, at start,
with the run's scenario (plain data); each returns a :data:`~vsp.recorder.mcap_recorder.Sink` that then receives
every message as it is written (topic, schema name, encoding, bytes, log time). See docs/realtime.md.
"""

from __future__ import annotations

import dataclasses
import gc
import importlib
import json
import logging
import math
import multiprocessing as mp
import os
import pickle
import signal
import time
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from pathlib import Path
from typing import Any

import numpy as np

from vsp.ipc.placement import apply_to_self, take_realtime_rank
from vsp.ipc.ring import FrameRing, RingSpec
from vsp.recorder import topics
from vsp.recorder.frame_record import FrameRecord, FrameWriter, RunConstants
from vsp.recorder.mcap_recorder import Recorder, Sink
from vsp.recorder.writer import WriterStats
from vsp.source.frame import Frame
from vsp.source.occlusion import Occlusion

log = logging.getLogger(__name__)

_START_TIMEOUT_S = 60.0
_F_SETPIPE_SZ = 1031  # fcntl: pipe capacity (Linux)


@dataclasses.dataclass(frozen=True)
class RecorderConfig:
    """What the recorder process needs (picklable)."""

    path: str
    rings: dict[str, RingSpec]
    chunk_size: int = 1 << 20
    compression: str = "zstd"
    parent_pid: int = 0
    sinks: tuple[str, ...] = ()
    scenario: dict[str, Any] | None = None
    force: bool = False
    cpus: tuple[int, ...] | None = None
    nice: int = 0


class RecorderFailed(RuntimeError):
    """The recorder process died or failed; the message says how."""


class RecorderBehind(RuntimeError):
    """The recorder is ``queue_frames`` frames behind (paced: the run ends rather than wait)."""


def _load_sink(spec: str, scenario: dict[str, Any] | None) -> Sink:
    module, _, name = spec.partition(":")
    factory = getattr(importlib.import_module(module), name)
    return factory(scenario)


def warm_up() -> None:
    """Make the first calls of a frame's messages before the run: load the native module and estimate one pose
    (``/tf/target_estimated``'s vpPose). Loading the module alone costs about 0.24 s of CPU; made at the first
    frame, it landed right after a paced run's clock started, on a CPU the world and the controller need. Without
    the native build the frames are written without an estimated pose, as before."""
    try:
        from vsp._core import estimate_pose  # native (vpPose), as Observation.pose loads it
    except ImportError as e:
        log.debug("recorder: no native module (%s): no estimated poses", e)
        return

    square = np.array([[-0.05, -0.05, 0.0], [0.05, -0.05, 0.0], [0.05, 0.05, 0.0], [-0.05, 0.05, 0.0]])
    uv = np.array([320.0, 240.0]) + 800.0 * square[:, :2] / 0.5  # the square 0.5 m ahead of an f = 800 px camera
    estimate_pose(square, uv, 800.0, 800.0, 320.0, 240.0)


def run_recorder(config: RecorderConfig, inbox: Connection, outbox: Connection) -> None:
    """Entry point of the recorder process: write what arrives until told to close or the controller is gone."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the controller's to handle: it closes the recording
    take_realtime_rank("recorder")
    apply_to_self(config.cpus, config.nice)
    rings = {key: FrameRing.attach(spec) for key, spec in config.rings.items()}
    rec = Recorder(config.path, compression=config.compression, chunk_size=config.chunk_size, force=config.force)
    for spec in config.sinks:
        rec.sinks.append(_load_sink(spec, config.scenario))
    stats = WriterStats()
    writer: FrameWriter | None = None
    occlusion: Occlusion | None = None
    lag_sum, error = 0.0, ""
    summarized, aborted, last_t_ns, last_frame = False, False, 0, -1
    warm_up()
    gc.collect()
    gc.freeze()  # what was built so far lives for the whole run: out of the collector's way
    outbox.send(("ready", os.getpid()))
    try:
        while True:
            if not inbox.poll(0.2):
                if config.parent_pid and os.getppid() != config.parent_pid:
                    log.warning("recorder: the controller process is gone; closing the recording")
                    break
                continue
            try:
                msg = pickle.loads(inbox.recv_bytes())
            except EOFError:  # the controller closed its end (or died): write what arrived, close
                break
            kind = msg[0]
            if kind in ("frame", "frames"):  # one frame, or a batch run's frames handed over a few at a time
                for one in (msg[1] if kind == "frames" else (msg,)):
                    _, record, ring_key, slot, gen, t_submit = one
                    t_start = time.perf_counter()
                    lag_ms = (t_start - t_submit) * 1e3
                    assert writer is not None, "a frame before the run's constants"
                    image = None
                    if ring_key is not None:
                        ring = rings[ring_key]
                        frame = ring.read(slot, gen)
                        image = frame.image
                        if occlusion is not None and image is not None:
                            image = occlusion.apply(Frame(record.frame, record.t, image)).image
                        if record.wMc is None:
                            record.wMc = frame.wMc
                    for _ in writer.messages(record, image):
                        pass
                    if ring_key is not None:
                        if not rings[ring_key].valid(slot, gen):
                            raise RuntimeError(f"frame ring: slot {slot} was overwritten while the recorder held it")
                        rings[ring_key].release_recorded(slot, gen)
                    job_ms = (time.perf_counter() - t_start) * 1e3
                    writer.timing(record, lag_ms, job_ms)
                    last_t_ns, last_frame = record.t_ns, record.frame
                    stats.frames += 1
                    stats.max_lag_ms = max(stats.max_lag_ms, lag_ms)
                    lag_sum += lag_ms
                    stats.busy_ms += (time.perf_counter() - t_start) * 1e3
            elif kind == "json":
                rec.write_json(msg[1], msg[2], msg[3])
            elif kind == "meta":
                rec.metadata(msg[1], msg[2])
            elif kind == "prepare":
                rec.prepare(msg[1])
            elif kind == "constants":
                constants: RunConstants = msg[1]
                writer = FrameWriter(rec, constants)
                if constants.occlusion is not None:
                    occ = Occlusion(constants.occlusion)
                    occlusion = None if occ.empty else occ
            elif kind == "summary":
                _, t_ns, summary, controller_side, t_sent = msg
                stats.mean_lag_ms = lag_sum / stats.frames if stats.frames else 0.0
                # The drain: how long the summary, sent as the run ended, waited behind the frames still queued.
                stats.drain_ms = (time.perf_counter() - t_sent) * 1e3
                stats = dataclasses.replace(stats, **controller_side)
                summary["recorder"] = stats.to_json()
                rec.write_json(topics.SUMMARY, t_ns, summary)
                rec.metadata("recorder", {k: json.dumps(v) for k, v in stats.to_json().items()})
                summarized = True
            elif kind == "close":
                break
            elif kind == "abort":  # the run failed before its first frame: keep nothing
                aborted = True
                break
    except BaseException as e:
        error = f"{type(e).__name__}: {e}"
        log.error("recorder: %s", error)
    finally:
        if not summarized and not aborted and not error and writer is not None:
            # The controller ended without closing the run (killed): the file still says what it holds.
            stats.mean_lag_ms = lag_sum / stats.frames if stats.frames else 0.0
            try:
                rec.write_json(topics.SUMMARY, last_t_ns, {
                    "status": "controller_lost", "iterations": stats.frames, "frames": stats.frames,
                    "reason": f"the controller process ended without closing the run; last frame recorded: "
                              f"{last_frame}", "recorder": stats.to_json(),
                })
            except Exception as e:
                error = f"writing the summary failed: {e}"
        t0 = time.perf_counter()
        for sink in rec.sinks:  # a live view's server, say: its clients see the end
            close = getattr(sink, "close", None)
            if callable(close):
                try:
                    close()
                except Exception as e:
                    log.warning("recorder: closing sink %r: %s", sink, e)
        try:
            if aborted:
                rec.abort()
            else:
                rec.close()
        except Exception as e:
            error = error or f"closing the recording failed: {e}"
        if not summarized:  # no summary arrived: the drain is the file's closing
            stats.drain_ms = (time.perf_counter() - t0) * 1e3
        try:
            outbox.send(("closed", stats.to_json(), error))
        except (BrokenPipeError, OSError):
            pass
        for ring in rings.values():
            if config.parent_pid and os.getppid() != config.parent_pid:
                ring.unlink()  # the controller died, perhaps before it unlinked the name
            ring.close()


class RecorderProcess:
    """The controller's handle on the recorder process.

    Parameters
    ----------
    path:
        The MCAP file to write (the process creates it).
    rings:
        The frame rings the pixels come from, by key.
    queue_frames:
        At most this many frames in flight (handed over, not yet serialized).
    chunk_size, compression:
        As for :class:`~vsp.recorder.Recorder`.
    sinks:
        Live-view taps to load in the recorder process (``"module:function"``).
    scenario:
        The run's scenario as plain data (given to the sinks).
    force:
        The file may exist (see :class:`~vsp.recorder.Recorder`).
    cpus, nice:
        The CPUs the recorder process runs on (None: any) and how much its ``nice`` value is raised
        (:mod:`vsp.ipc.placement`).
    """

    def __init__(
        self,
        path: str | Path,
        rings: dict[str, FrameRing],
        queue_frames: int = 256,
        chunk_size: int = 1 << 20,
        compression: str = "zstd",
        sinks: tuple[str, ...] = (),
        scenario: dict[str, Any] | None = None,
        force: bool = False,
        cpus: tuple[int, ...] | None = None,
        nice: int = 0,
    ) -> None:
        self.path = Path(path)
        self.rings = rings
        self.queue_frames = int(queue_frames)
        ctx = mp.get_context("spawn")
        inbox_r, self._inbox = ctx.Pipe(duplex=False)
        self._outbox, outbox_w = ctx.Pipe(duplex=False)
        try:  # room for every record in flight without blocking the controller (best effort; 64 KiB otherwise)
            import fcntl

            fcntl.fcntl(self._inbox.fileno(), _F_SETPIPE_SZ, 1 << 20)
        except OSError:
            pass
        self.config = RecorderConfig(
            path=str(path), rings={k: r.spec for k, r in rings.items()}, chunk_size=chunk_size,
            compression=compression, parent_pid=os.getpid(), sinks=tuple(sinks), scenario=scenario, force=force,
            cpus=cpus, nice=nice,
        )
        self.process: BaseProcess = ctx.Process(
            target=run_recorder, args=(self.config, inbox_r, outbox_w), name="vsp-recorder", daemon=True
        )
        self.process.start()
        inbox_r.close()
        outbox_w.close()
        self.submitted: dict[str, int] = {k: 0 for k in rings}
        self._recorded_before: dict[str, int] = {k: r.recorded for k, r in rings.items()}
        self.frames = 0
        self.max_in_flight = 0
        self.blocked_count = 0
        self.blocked_ms = 0.0
        self.result: tuple[dict[str, Any], str] | None = None
        self._ready = False
        #: Frames handed over per message: 1 (each at once: a paced run, a live view); a batch run sets more, so that
        #: the pipe is written and the recorder woken once per few frames (their slots stay held meanwhile).
        self.frames_per_send = 1
        self._pending: list[tuple[Any, ...]] = []

    def wait_ready(self, timeout_s: float = _START_TIMEOUT_S) -> None:
        """Wait until the process has opened the file and attached the rings."""
        if self._ready:
            return
        if not self._outbox.poll(timeout_s):
            raise RecorderFailed(f"the recorder process did not start within {timeout_s:g} s ({self.describe()})")
        try:
            msg = self._outbox.recv()
        except EOFError:
            self.process.join(5.0)
            raise RecorderFailed(f"the recorder process ended while starting ({self.describe()})") from None
        if msg[0] != "ready":
            raise RecorderFailed(f"the recorder process failed to start: {msg}")
        self._ready = True

    # -- state -----------------------------------------------------------------------------------------------------
    def describe(self) -> str:
        from vsp.world.process import describe_exit

        return describe_exit(self.process)

    @property
    def failure(self) -> str | None:
        """How the recorder process ended, when it did before being told to close; None while it runs."""
        if self.process.is_alive():
            return None
        return self.describe()

    def in_flight(self) -> int:
        """Frames handed over and not yet serialized."""
        return sum(
            self.submitted[k] - (r.recorded - self._recorded_before[k]) for k, r in self.rings.items()
        )

    def has_room(self) -> bool:
        return self.in_flight() < self.queue_frames

    def wait_for_room(self, paced: bool) -> None:
        """Return when another frame may be handed over. Batch (``paced`` False): wait for the recorder (counted
        as blocked time); paced: :class:`RecorderBehind` at once. :class:`RecorderFailed` when it died."""
        if self.has_room():
            return
        if paced:
            raise RecorderBehind(
                f"the recorder fell {self.in_flight()} frames behind (recording queue bound {self.queue_frames}): "
                "a paced run does not wait for it"
            )
        self.flush()  # the recorder cannot make room for frames it has not been given
        t0 = time.perf_counter()
        self.blocked_count += 1
        while not self.has_room():
            why = self.failure
            if why is not None:
                raise RecorderFailed(f"the recorder process died ({why})")
            time.sleep(2e-4)
        self.blocked_ms += (time.perf_counter() - t0) * 1e3

    # -- hand-over -------------------------------------------------------------------------------------------------
    def flush(self) -> None:
        """Hand over the frames held back (:attr:`frames_per_send` > 1), as one message."""
        if self._pending:
            pending, self._pending = self._pending, []
            self._write(("frames", pending))

    def _send(self, msg: tuple[Any, ...]) -> None:
        self.flush()  # the frames held back go first: the recorder sees everything in order
        self._write(msg)

    def _write(self, msg: tuple[Any, ...]) -> None:
        try:
            self._inbox.send_bytes(pickle.dumps(msg, protocol=pickle.HIGHEST_PROTOCOL))
        except (BrokenPipeError, OSError) as e:
            raise RecorderFailed(f"the recorder process died ({self.failure or e})") from None

    def prepare(self, names: list[str]) -> None:
        self._send(("prepare", names))

    def constants(self, constants: RunConstants) -> None:
        self._send(("constants", constants))

    def write_json(self, topic: str, t_ns: int, message: dict[str, Any]) -> None:
        self._send(("json", topic, t_ns, message))

    def metadata(self, name: str, data: dict[str, str]) -> None:
        self._send(("meta", name, data))

    def submit_frame(
        self, record: FrameRecord, ring_key: str | None, slot: int = -1, gen: int = 0, in_flight: int | None = None
    ) -> None:
        """Hand over one frame: its record, and where its pixels are (``ring_key``, ``slot``, ``gen``; None: no
        image). The slot is the recorder's to release from now on. ``in_flight``: :meth:`in_flight` just before,
        when the caller has it (not asked for again on the frame's path)."""
        frame_msg = ("frame", record, ring_key, slot, gen, time.perf_counter())
        if self.frames_per_send > 1:
            self._pending.append(frame_msg)
            if len(self._pending) >= self.frames_per_send:
                self.flush()
        else:
            self._send(frame_msg)
        if ring_key is not None:
            self.submitted[ring_key] += 1
        self.frames += 1
        now = self.in_flight() if in_flight is None else in_flight + (ring_key is not None)
        self.max_in_flight = max(self.max_in_flight, now)

    def copy_frame(self, ring_key: str, frame: Frame) -> tuple[int, int]:
        """Copy a frame's pixels into the controller's own recording ring (a source that is not a ring); returns
        ``(slot, gen)``, held for the recorder. Only when :meth:`has_room` (the ring has a slot per frame in
        flight, plus spares)."""
        ring = self.rings[ring_key]
        written = ring.write(frame.index, frame.t, math.nan, frame.image, frame.cMo_true)
        if written is None:
            raise RecorderBehind(f"the recording ring has no free slot ({self.in_flight()} frames in flight)")
        slot, gen = written
        ring.claim(slot, gen)
        return slot, gen

    def close(
        self, summary: dict[str, Any] | None = None, t_ns: int = 0, timeout_s: float = 120.0, discard: bool = False
    ) -> WriterStats:
        """Write the summary (the recorder adds its own statistics to it), close the file, wait for the process.
        Returns the recorder's statistics; :class:`RecorderFailed` when it failed. ``discard``: the run failed
        before its first frame: the file is not kept (:meth:`vsp.recorder.Recorder.abort`: an existing file stays as
        it was; a recording that holds frames is closed as usual)."""
        try:
            if discard:
                self._send(("abort",))
            else:
                if summary is not None:
                    controller_side = {
                        "max_queue_frames": self.max_in_flight, "blocked_count": self.blocked_count,
                        "blocked_ms": self.blocked_ms, "capacity_frames": self.queue_frames,
                    }
                    self._send(("summary", t_ns, summary, controller_side, time.perf_counter()))
                self._send(("close",))
        except RecorderFailed:
            pass
        self._inbox.close()
        stats, error = WriterStats(), ""
        if self._outbox.poll(timeout_s):
            try:
                msg = self._outbox.recv()
                stats = WriterStats(**{k: v for k, v in msg[1].items() if k != "fell_behind"})
                error = msg[2]
            except EOFError:
                error = f"the recorder process died ({self.describe()})"
        else:
            error = "the recorder process did not close the recording in time"
        self.process.join(10.0)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(1.0)
        stats.blocked_count, stats.blocked_ms = self.blocked_count, self.blocked_ms
        stats.capacity_frames = self.queue_frames
        if error:
            raise RecorderFailed(error)
        return stats

    def kill(self) -> None:
        """Stop the process at once (after a failure elsewhere)."""
        if self.process.is_alive():
            self.process.kill()
        self.process.join(1.0)

"""The servo loop with the simulated world and the recorder in their own processes (see docs/realtime.md).

::

    world process (robot + camera)  --frame ring-->  controller (this process)  --records (pipe)-->  recorder process
      integrate the newest command  <--mailbox---     tracker -> features -> law    pixels from the ring    MCAP file

:class:`ProcessServoLoop` is a :class:`~vsp.pipeline.loop.ServoLoop` whose frame source is the world's ring
(:class:`~vsp.source.ring.RingSource`), whose robot is the command mailbox
(:class:`~vsp.robot.mailbox.MailboxRobot`) and whose recording goes to a
:class:`~vsp.recorder.process.RecorderProcess`. The per-frame step, the pacing, the drop count and the recorded
messages are the loop's own. Another frame source (a video, a camera) keeps its place; its frames are copied once
into a recording ring for the recorder. ``world_process=False`` keeps the world in this process (batch, lock-step in
one process) with the recorder still in its own.

A process of the run failing ends the run cleanly (the robot stopped, the summary says why, exit 1 from
``vsp run``): the world dying, or sending no frame for a while (``world_failed``); the recorder dying
(``recorder_failed``; its file is then incomplete); the recorder a whole recording queue behind in a paced run
(``recorder_behind``: the file is valid and holds every frame processed before).
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np

from vsp import __version__
from vsp.ipc.placement import choose_placement, pinned
from vsp.ipc.ring import FrameRing, slots_for_queue
from vsp.layout import payloads, topics
from vsp.pipeline.driver import Driver
from vsp.pipeline.goal import TargetLost
from vsp.pipeline.loop import RunSummary, ServoLoop, SetupError, StepResult
from vsp.pipeline.tap import RecordingTap
from vsp.recorder.process import RecorderBehind, RecorderFailed, RecorderProcess
from vsp.recorder.writer import WriterStats
from vsp.robot.mailbox import MailboxRobot, RobotFailed
from vsp.scenario import Scenario, ScenarioError
from vsp.source.base import FrameSource, IdleWindow, SlotSource
from vsp.source.frame import Frame
from vsp.source.ring import RingSource, SourceFailed
from vsp.source.simulated import RenderedSource
from vsp.world.process import WorldProcess
from vsp.world.simulated_world import ACQUIRE_TIMEOUT_S

log = logging.getLogger(__name__)

_WORLD_KEY, _OWN_KEY = "world", "own"

#: Frames a batch run hands to the recorder per message (a paced run: each at once). Measured: the hand-off's CPU
#: on the controller's thread 90-110 -> 51-55 us a frame (the pipe write and the recorder's wake-up once per 8
#: frames, docs/performance.md); a controller killed outright loses at most the 7 frames it held back.
BATCH_FRAMES_PER_SEND = 8


class ProcessServoLoop(ServoLoop):
    """One run with the world and the recorder in their own processes.

    Parameters
    ----------
    scenario:
        The validated scenario.
    out:
        The MCAP file the recorder process writes (None: not recorded).
    realtime:
        Paced by the wall clock (the world renders frame j at t0 + j / rate); False: batch, lock-step.
    source:
        Frames from elsewhere (a video, a camera): no world process, the recorder still in its own.
    world_process:
        Run the simulated world in its own process (default); False: in this process (batch).
    sinks:
        Live-view taps loaded in the recorder process (``"module:function"``, see :mod:`vsp.recorder.process`).
    chunk_size, compression:
        Of the MCAP file.
    force:
        ``out`` may exist (replaced, as :func:`~vsp.pipeline.run.run_scenario` does).
    placement:
        Where the processes run (:mod:`vsp.ipc.placement`): ``"off"`` (the scheduler decides), ``"pin"`` (the
        controller's loop on one CPU, the recorder on the others at a lower priority, the world not pinned) or
        ``"auto"`` (pin when other programs leave the machine free).
    world_trace:
        Where the world writes its per-frame trace (``bench/bench_drops.py``; empty: none).
    acquire_timeout_s:
        Paced, with the world process: how long the world waits for the command answering frame 0 (the acquisition
        frame, answered before its clock starts) before it ends the run (``world_failed``).
    loop_options:
        The rest of :class:`~vsp.pipeline.loop.ServoLoop`'s options (``max_duration_s``, ``supersample``,
        ``queue_frames``, ``queue_bytes``, ``stop_request``, ``goal_image``).
    """

    def __init__(
        self,
        scenario: Scenario,
        out: str | Path | None = None,
        *,
        realtime: bool = False,
        source: FrameSource | None = None,
        world_process: bool = True,
        sinks: tuple[str, ...] = (),
        chunk_size: int | None = None,
        compression: str = "zstd",
        force: bool = False,
        placement: str = "off",
        world_trace: str = "",
        acquire_timeout_s: float = ACQUIRE_TIMEOUT_S,
        **loop_options: Any,
    ) -> None:
        self.out = Path(out) if out is not None else None
        self.placement = choose_placement(placement, paced=realtime)
        place = self.placement
        self.world: WorldProcess | None = None
        self.recorder_process: RecorderProcess | None = None
        self._own_ring: FrameRing | None = None
        cam = scenario.camera
        rendered = scenario.features == "rendered"
        frame_bytes = cam.width * cam.height if rendered else 0
        queue_frames = int(loop_options.get("queue_frames", 256))
        n_slots = slots_for_queue(queue_frames, frame_bytes, loop_options.get("queue_bytes", 256 << 20))
        robot = None
        self.camera_name = "RenderedSource" if rendered else "IdealSource"
        try:
            if source is None and world_process:
                self.world = WorldProcess(
                    scenario, n_slots, supersample=int(loop_options.get("supersample", 4)), lockstep=not realtime,
                    cpus=place.world, trace=world_trace, acquire_timeout_s=acquire_timeout_s,
                )
                self.world.start()
                world = self.world
                source = RingSource(
                    world.ring, world.frame_signal, lambda: None if world.alive else world.describe(), cam.rate_hz,
                    start=world.command_signal.post,  # go: the paced world publishes frame 0 at the first grab
                )
                robot = MailboxRobot(
                    world.mailbox, world.command_signal, lockstep=not realtime,
                    robot_failure=lambda: None if world.alive else world.describe(),
                    applied_signal=world.applied_signal,
                )
            elif source is not None:
                self.camera_name = type(source).__name__
            try:  # everything that can refuse the run (the goal taught, the law built) before the output is touched
                super().__init__(scenario, None, source=source, robot=robot, realtime=realtime, **loop_options)
            except (TargetLost, ScenarioError):
                raise
            except ValueError as e:
                raise SetupError(str(e)) from e
            if self.out is not None:
                if self.world is not None:
                    rings = {_WORLD_KEY: self.world.ring}
                else:
                    w, h = (cam.width, cam.height) if rendered else (0, 0)
                    self._own_ring = FrameRing.create(n_slots, w, h)
                    rings = {_OWN_KEY: self._own_ring}
                if chunk_size is None:
                    chunk_size = (1 << 20) if rendered else (64 << 10)
                self.recorder_process = RecorderProcess(
                    self.out, rings, queue_frames=queue_frames, chunk_size=chunk_size, compression=compression,
                    sinks=sinks, scenario=scenario.to_dict(), force=force, cpus=place.recorder,
                    nice=place.recorder_nice,
                )
                if not self.paced:  # batch: one pipe write (and one wake-up of the recorder) per 8 frames
                    self.recorder_process.frames_per_send = BATCH_FRAMES_PER_SEND
                if self._own_ring is not None and isinstance(self.source, RenderedSource) and not (
                    scenario.occlusion.occluders or scenario.occlusion.blank
                ):  # the camera draws into the recording ring (occluded frames are the step's copies: copied)
                    self.source.draw_into(self._own_ring)
            if self.world is not None:
                self.world.wait_running()
            if self.recorder_process is not None:
                self.recorder_process.wait_ready()
            self._unlink()  # every process has attached: no name is left behind whatever ends next
        except BaseException:
            self._close_processes()
            raise

    # -- the loop's parts -------------------------------------------------------------------------------------------
    def process(self, frame: Frame) -> StepResult:
        rp = self.recorder_process
        if rp is not None:
            why = rp.failure
            if why is not None:
                raise RecorderFailed(f"the recorder process died ({why})")
            rp.wait_for_room(self.paced)
        if isinstance(self.robot, MailboxRobot):
            self.robot.frame = frame.index
        return super().process(frame)

    def run(self) -> RunSummary:
        """Drive the run (see :class:`ProcessDriver`); the processes are stopped and closed whatever ends it."""
        tap = ProcessTap(self) if self.recorder_process is not None else None
        driver = ProcessDriver(
            self, self.scenario, self.process, self.source, self.robot, target=self.target, now=self._now,
            paced=self.paced, owns_source=True, tap=tap, max_duration_s=self.max_duration_s,
            stop_request=self.stop_request, progress=self.progress,
        )
        try:
            with pinned(self.placement.controller):
                return driver.run()
        finally:
            self._close_processes()

    # -- processes -------------------------------------------------------------------------------------------------
    def _unlink(self) -> None:
        if self.world is not None:
            self.world.unlink()
        if self._own_ring is not None:
            self._own_ring.unlink()

    def _close_processes(self) -> None:
        if self.recorder_process is not None and self.recorder_process.process.is_alive():
            self.recorder_process.close()
        if self.world is not None:
            self.world.close()
        if self._own_ring is not None:
            self._own_ring.unlink()
            self._own_ring.close()


class ProcessTap(RecordingTap):
    """The recording tap (:class:`vsp.recorder.base.RecordingTap`) of a run whose recorder is a
    :class:`~vsp.recorder.process.RecorderProcess`: each frame's record goes through its pipe, the pixels stay in
    (or are copied once into) a ring; the summary and the file's closing are the recorder process's."""

    def __init__(self, loop: ProcessServoLoop) -> None:
        super().__init__(None, loop.scenario, loop.goal, loop.law)  # type: ignore[arg-type]  # in its own process
        self.loop = loop
        assert loop.recorder_process is not None
        self.rp: RecorderProcess = loop.recorder_process
        self.failure_reported = False
        # The ring holding the source's frames, when the recorder reads it (asked once: a protocol check per frame
        # costs tens of microseconds): the slots are handed over, not copied.
        source = loop.source
        self._slot_source = source if isinstance(source, SlotSource) else None
        self._slot_key = next(
            (k for k, r in self.rp.rings.items() if self._slot_source is not None and r is self._slot_source.ring), None
        )

    @property
    def path(self) -> Path | None:
        return self.loop.out

    def start(self, simulated_source: bool, t0_ns: int, metadata: dict[str, str], idle: IdleWindow | None) -> None:
        loop, rp, s = self.loop, self.rp, self.scenario
        metadata = dict(metadata)
        metadata["source"] = loop.camera_name
        parts = (("world", loop.world), ("recorder", loop.recorder_process))
        metadata["processes"] = ", ".join(name for name, p in parts if p is not None)
        metadata["placement"] = loop.placement.describe()
        rp.prepare(self.topics(simulated_source))
        rp.write_json(topics.SCENARIO, t0_ns, payloads.scenario_payload(s.to_dict(), __version__))
        rp.metadata("scenario", {"toml_json": json.dumps(s.to_dict()), "vsp_version": __version__})
        rp.metadata("vsp", metadata)
        constants = self.constants()
        if loop.world is None:
            constants.occlusion = None  # the recording ring gets the frames as the controller saw them
        rp.constants(constants)

    def frame(
        self,
        t_ns: int,
        step: StepResult,
        wMc: np.ndarray | None,
        dropped_before: int,
        dropped_total: int,
        latency_ms: float,
        stages: dict[str, float],
    ) -> float:
        t0 = time.perf_counter()
        rp = self.rp
        in_flight = rp.in_flight()
        record = self.frame_record(t_ns, step, wMc, dropped_before, dropped_total, latency_ms, stages, in_flight)
        key, slot, gen = None, -1, 0
        held = self._slot_source.take_slot() if self._slot_source is not None and self._slot_key is not None else None
        if held is not None:  # the pixels stay where they are; the world's slot also holds the camera pose
            key, (slot, gen) = self._slot_key, held
            if key == _WORLD_KEY:
                record.wMc = None
        elif step.frame.image is not None and _OWN_KEY in rp.rings:
            key = _OWN_KEY
            slot, gen = rp.copy_frame(_OWN_KEY, step.frame)
        record_ms = (time.perf_counter() - t0) * 1e3
        record.timing["stages_ms"] = {**stages, "record": record_ms}
        rp.submit_frame(record, key, slot, gen, in_flight=in_flight)
        return record_ms

    def drain(self) -> tuple[WriterStats | None, BaseException | None]:
        """The robot has been told to stop: wait for the world to end (its last state is the run's end); the
        recorder drains when it closes the file (:meth:`finish`)."""
        if self.loop.world is not None:
            self.loop.world.stop()
        why = self.rp.failure
        if why is not None and not self.failure_reported:
            return None, RecorderFailed(f"the recorder process died ({why})")
        return None, None

    def finish(self, t_ns: int, summary: RunSummary, writer_stats: WriterStats | None, failing: bool = False) -> None:
        """The summary into the recording (the recorder adds its statistics), then the file closed; a failing run
        that handed over no frame leaves no file (the recorder discards it)."""
        loop = self.loop
        summary.source = loop.camera_name
        if loop.world is not None:
            state = loop.world.mailbox.state()
            summary.world = {
                "process": True, "lockstep": loop.world.lockstep, "frames_published": loop.world.ring.published,
                "frames_skipped_ring_full": loop.world.ring.skipped, "frames_skipped_late": loop.world.ring.late,
                "watchdog_trips": state.watchdog_trips, "watchdog_periods": self.scenario.safety.watchdog_periods,
                "placement": loop.placement.describe(), "acquisition_ms": loop.world.ring.acquisition_s * 1e3,
            }
        if self.rp.failure is not None:  # died (the run says so): nothing can be written any more
            self.rp.kill()
            return
        if failing and self.rp.frames == 0:
            self.rp.close(discard=True)
            return
        summary.recorder = self.rp.close(summary.to_dict(), t_ns).to_json()


class ProcessDriver(Driver):
    """The driver of a :class:`ProcessServoLoop`: the same loop; a process of the run failing ends it cleanly
    (see the module docstring)."""

    def __init__(self, loop: ProcessServoLoop, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.loop = loop

    def _ending(self, e: BaseException) -> tuple[str, str] | None:
        if isinstance(e, (SourceFailed, RobotFailed)):
            return "world_failed", f"{e}: the robot was stopped"
        if isinstance(e, RecorderFailed):
            if isinstance(self.tap, ProcessTap):
                self.tap.failure_reported = True
            return "recorder_failed", f"{e}: the robot was stopped; the recording is incomplete"
        if isinstance(e, RecorderBehind):
            return "recorder_behind", f"{e}; the robot was stopped, every frame processed before is recorded"
        return None


def run_in_processes(
    scenario: Scenario, out: str | Path | None = None, *, realtime: bool = False, **options: Any
) -> RunSummary:
    """Run ``scenario`` with the world and the recorder in their own processes (``options``: those of
    :class:`ProcessServoLoop`). The recording is finished (a valid MCAP file) whatever ends the run, unless the
    recorder itself died."""
    return ProcessServoLoop(scenario, out, realtime=realtime, **options).run()

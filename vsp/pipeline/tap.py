"""The recording tap: what a run hands the recording thread (the header, each frame's messages, the summary).

The driver calls :meth:`RecordingTap.submit_frame` once per processed frame; the messages are built and written by
the :class:`~vsp.recorder.writer.BackgroundWriter`'s thread, off the loop's latency path.
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path
from typing import Iterator

import numpy as np

from vsp import __version__
from vsp.control.base import ControlLaw, Goal, PlanningLaw
from vsp.layout import payloads, topics
from vsp.pipeline.step import StepResult
from vsp.pipeline.summary import RunSummary
from vsp.recorder import Recorder
from vsp.recorder.frame_record import FrameRecord, FrameWriter, RunConstants
from vsp.recorder.writer import BackgroundWriter, WriterStats
from vsp.scenario import Scenario
from vsp.source.base import IdleWindow

log = logging.getLogger(__name__)


def chunk_size(scenario: Scenario) -> int:
    """The MCAP chunk size of a live recording of ``scenario``.

    A run killed without warning (SIGKILL, power loss) loses the chunk being written: 1 MiB holds ~3 rendered VGA
    frames, 64 KiB ~27 frames of an image-less (ideal) run, ~1 s at 30 Hz.
    """
    return (1 << 20) if scenario.features == "rendered" else (64 << 10)


class RecordingTap:
    """Writes a run of ``scenario`` to ``recorder`` through a background writer.

    Parameters
    ----------
    recorder:
        The open recorder (the caller closes it).
    scenario, goal, law:
        What the run servoes to and with (the goal's desired pixels and the law's plan are recorded).
    """

    def __init__(
        self,
        recorder: Recorder,
        scenario: Scenario,
        goal: Goal,
        law: ControlLaw,
        *,
        queue_frames: int = 256,
        queue_bytes: int = 256 << 20,
    ) -> None:
        self.recorder = recorder
        self.scenario = scenario
        self.goal = goal
        self.law = law
        self.calibration = scenario.camera.intrinsics  # the true intrinsics
        self.queue_frames = queue_frames
        self.queue_bytes = queue_bytes
        self.writer: BackgroundWriter | None = None
        self._plan_recorded = False  # law "planned": its plan goes into the recording once
        self._planned_key: object = None  # the plan whose image paths were last handed over
        self._frame_writer: FrameWriter | None = None
        # Asked once (the law does not change during a run; a protocol check costs tens of microseconds a frame).
        self._planning_law: PlanningLaw | None = law if isinstance(law, PlanningLaw) else None

    # -- the RecordingTap protocol (vsp.recorder.base) ---------------------------------------------------------------
    @property
    def path(self) -> Path | None:
        return self.recorder.path

    def start(self, simulated_source: bool, t0_ns: int, metadata: dict[str, str], idle: IdleWindow | None) -> None:
        """Register the run's topics, start the writer thread and queue the header."""
        self.recorder.prepare(self.topics(simulated_source))
        self.writer = BackgroundWriter(self.queue_frames, self.queue_bytes, idle=idle)
        self.submit_header(self.writer, t0_ns, metadata)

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
        """Queue one frame's messages (see :meth:`submit_frame`)."""
        assert self.writer is not None, "start() first"
        return self.submit_frame(self.writer, t_ns, step, wMc, dropped_before, dropped_total, latency_ms, stages)

    def drain(self) -> tuple[WriterStats | None, BaseException | None]:
        """Wait for the writer thread to write everything queued; its statistics and its error."""
        if self.writer is None:
            return None, None
        self.writer.close(raise_errors=False)
        return self.writer.stats, self.writer.error

    def finish(self, t_ns: int, summary: RunSummary, writer_stats: WriterStats | None, failing: bool = False) -> None:
        """The summary into the recording; the caller owns the Recorder (``run_scenario`` aborts it on an exception:
        with no frame it keeps nothing)."""
        self.write_summary(t_ns, summary, writer_stats)

    # -- the MCAP messages -------------------------------------------------------------------------------------------

    def topics(self, simulated_source: bool) -> list[str]:
        """The topics this run writes (registered before the first frame)."""
        names = [topics.SCENARIO, topics.CALIBRATION, topics.ANNOTATIONS, topics.FEATURES, topics.ERROR,
                 topics.COMMAND, topics.TIMING, topics.SUMMARY, topics.TF_TARGET_ESTIMATED]
        if self.scenario.features == "rendered":
            names.append(topics.IMAGE)
        if simulated_source:
            names += [topics.TF_CAMERA, topics.TF_TARGET]
        if isinstance(self.law, PlanningLaw):
            names += [topics.PLAN, topics.TRACKING]
        return names

    def submit_header(self, writer: BackgroundWriter, t0_ns: int, meta: dict[str, str]) -> None:
        """The scenario message and the ``scenario`` and ``vsp`` metadata records."""
        rec, s = self.recorder, self.scenario
        scenario_msg = payloads.scenario_payload(s.to_dict(), __version__)

        def header() -> None:
            rec.write_json(topics.SCENARIO, t0_ns, scenario_msg)
            rec.metadata("scenario", {"toml_json": json.dumps(s.to_dict()), "vsp_version": __version__})
            rec.metadata("vsp", meta)

        writer.submit(header)

    def write_summary(self, t_ns: int, summary: RunSummary, writer_stats: WriterStats | None) -> None:
        """The summary message and the ``recorder`` metadata record (after the writer thread has finished)."""
        self.recorder.write_json(topics.SUMMARY, t_ns, summary.to_dict())
        if writer_stats is not None:
            self.recorder.metadata("recorder", {k: json.dumps(v) for k, v in writer_stats.to_json().items()})

    def constants(self) -> RunConstants:
        """What every frame's messages share (encoded once per run)."""
        occlusion = self.scenario.occlusion
        empty = not (occlusion.occluders or occlusion.blank)
        return RunConstants(
            camera=self.calibration, intrinsics=self.goal.intrinsics, target=self.goal.target,
            uv_star=self.goal.uv_star, law=self.law.name, occlusion=None if empty else occlusion,
        )

    def frame_record(
        self,
        t_ns: int,
        step: StepResult,
        wMc: np.ndarray | None,
        dropped_before: int,
        dropped_total: int,
        latency_ms: float,
        stages: dict[str, float],
        queue_frames: int,
    ) -> FrameRecord:
        """The frame as the recorder needs it (:class:`~vsp.recorder.frame_record.FrameRecord`)."""
        frame, obs, cmd, detections = step.frame, step.observation, step.command, step.detections
        law = self._planning_law
        planned, changed, plan_msg = None, False, None
        if law is not None:
            # The planned paths change only when the law (re)plans: handed over then, not every frame.
            plan_key = law.plan
            if plan_key is not self._planned_key or plan_key is None:
                self._planned_key = plan_key
                planned, changed = law.planned_image_paths(), True
            plan_msg = law.plan_record() if not self._plan_recorded else None
            self._plan_recorded = self._plan_recorded or plan_msg is not None
        return FrameRecord(
            t_ns=t_ns, frame=frame.index, t=frame.t, wMc=wMc, cMo_true=frame.cMo_true, indices=obs.indices,
            uv=obs.uv, tag_ids=np.asarray(detections.ids, dtype=np.int64).tolist(), tracker_path=detections.path,
            error=cmd.error,
            velocity=step.velocity, status=cmd.status, condition_number=cmd.condition_number, error_px=step.error_px,
            outcome=step.outcome, plan=plan_msg, tracking=cmd.extras.get("tracking"), planned=planned,
            planned_changed=changed,
            timing={
                "stages_ms": stages, "latency_ms": latency_ms, "dropped_before": dropped_before,
                "dropped_total": dropped_total, "queue_frames": queue_frames,
            },
        )

    def submit_frame(
        self,
        writer: BackgroundWriter,
        t_ns: int,
        step: StepResult,
        wMc: np.ndarray | None,
        dropped_before: int,
        dropped_total: int,
        latency_ms: float,
        stages: dict[str, float],
    ) -> float:
        """Hand the frame's messages to the writer thread; returns the milliseconds that took (the record stage)."""
        t0 = time.perf_counter()
        if self._frame_writer is None:
            self._frame_writer = FrameWriter(self.recorder, self.constants())
        frame_writer = self._frame_writer
        record = self.frame_record(
            t_ns, step, wMc, dropped_before, dropped_total, latency_ms, stages, writer.queued_frames()
        )
        image, obs = step.frame.image, step.observation

        def write_frame() -> Iterator[None]:
            # A generator: the writer may pause at each yield while the loop is busy (see BackgroundWriter).
            return frame_writer.messages(record, image, obs)

        writer.submit(write_frame, nbytes=image.nbytes if image is not None else 0, frame=True)
        record_ms = (time.perf_counter() - t0) * 1e3
        record.timing["stages_ms"] = {**stages, "record": record_ms}
        writer.submit(lambda: frame_writer.timing(record, writer.last_lag_ms, writer.last_job_ms))
        return record_ms

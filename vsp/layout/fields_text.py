"""What every recorded field means: the text of the field reference in ``docs/recording.md``.

Keys are the dotted field names :func:`vsp.layout.fields_doc.walk` yields from the schemas; a field missing here
(or described here but gone from the schemas) fails the generation (see :mod:`vsp.layout.fields_doc`).
"""

from __future__ import annotations

_STAGES = "acquire, detect, features, law, robot, record"
_STAGE_KEY = f"stages_ms.{{{_STAGES}}}"

#: Descriptions shared by several schemas (a schema's own entry wins).
SHARED_DOCS: dict[str, str] = {
    "frame": "the frame's index (the source's count; gaps are dropped frames)",
    "t": "the frame's time (s): since the first frame for simulated and recorded sources, the capture time for a "
         "camera",
}

_SUMMARY = {
    "status": "how the run ended: `converged`, `max_iterations`, `target_lost`, `singular`, `diverged`, "
              "`end_of_stream`, `max_duration`, `interrupted`, `error` ([statuses.md](statuses.md))",
    "iterations": "frames processed",
    "final_error_px": "the last frame's largest \\|s - s*\\| over the points (px)",
    "final_translation_error_m": "distance of the final true camera position to the desired one (m; null without "
                                 "ground truth)",
    "final_rotation_error_deg": "angle of the final true camera rotation to the desired one (deg; null without "
                                "ground truth)",
    "min_border_margin_px": "smallest distance of a target point to the image border over the frames with every "
                            "point in front of the camera (px, negative once outside; null without ground truth)",
    "camera_path_length_m": "length of the camera's path (m; simulated robot)",
    "max_target_distance_m": "largest distance camera -> target origin over the run (m)",
    "min_target_distance_m": "smallest distance camera -> target origin over the run (m)",
    "loop_rate_hz": "frames processed per second of wall time, the whole run",
    "recording": "the MCAP file written (null: not recorded)",
    "law": "the control law",
    "scenario": "the scenario's `name`",
    "condition_number_min": "smallest condition number of the inverted interaction matrix over the run",
    "condition_number_max": "largest condition number of the inverted interaction matrix over the run",
    "frames": "frames processed (= `iterations`)",
    "reason": "the detail of `status` (empty when it says it all), e.g. \"a target point is behind the camera\"",
    "source": "the frame source's class (`RenderedSource`, `IdealSource`, `VideoFileSource`, `ImageFolderSource`, "
              "`CameraSource`)",
    "realtime": "paced by the wall clock (`--realtime`, a camera)",
    "target_rate_hz": "the source's frame rate (Hz)",
    "achieved_rate_hz": "frames processed per second between the first and the last command (Hz)",
    "frames_captured": "frames the source captured (processed + dropped)",
    "dropped_frames": "frames captured but not processed: the loop was busy when a newer one came",
    "lost_frames": "frames processed with the target lost (zero velocity sent)",
    "latency_ms": "frame capture to command sent (ms), over the run's frames",
    "latency_ms.{p50, p99, max}": "its median, 99th percentile and maximum (ms; null without frames)",
    "stages_ms": "per stage, the time each frame spent in it (ms; see *Stage times and latency*)",
    _STAGE_KEY: "one stage",
    f"{_STAGE_KEY}.p50": "median over the frames (ms)",
    f"{_STAGE_KEY}.p99": "99th percentile (ms)",
    f"{_STAGE_KEY}.max": "maximum (ms)",
    f"{_STAGE_KEY}.mean": "mean (ms)",
    "recorder": "how the recorder (its process, or the recording thread) kept up (null when not recorded); also the "
    "`recorder` metadata record",
    "recorder.frames": "frames handed to the writer",
    "recorder.max_queue_frames": "deepest the queue got (frames)",
    "recorder.max_queue_mb": "deepest the queue got (MB of images)",
    "recorder.max_lag_ms": "longest time from handing a frame over to the writer starting on it (ms)",
    "recorder.mean_lag_ms": "mean of that time (ms)",
    "recorder.blocked_count": "how often the loop waited for room in a full queue",
    "recorder.blocked_ms": "how long it waited in all (ms)",
    "recorder.drain_ms": "time to write what was still queued when the run ended (ms)",
    "recorder.busy_ms": "total time the writer spent writing (ms)",
    "recorder.capacity_frames": "the queue's bound in frames",
    "recorder.capacity_mb": "the queue's bound in MB of images",
    "recorder.fell_behind": "the loop had to wait for the writer at least once",
    "latency_world_ms": "the world's part of the latency: capture to the frame being available to the controller "
                        "(ms; the camera's own delay, the rendering in simulation)",
    "latency_world_ms.{p50, p99, max, mean}": "its median, 99th percentile, maximum and mean (ms)",
    "latency_controller_ms": "the controller's part of the latency: frame available to command sent (ms)",
    "latency_controller_ms.{p50, p99, max, mean}": "its median, 99th percentile, maximum and mean (ms)",
    "world": "the simulated world in its own process (null when it ran in the controller's process)",
    "world.process": "the world ran in a process of its own",
    "world.lockstep": "lock-step with the controller (batch) rather than paced by the wall clock",
    "world.frames_published": "frames the world wrote into the frame ring",
    "world.frames_skipped_ring_full": "frames the world could not write because every ring slot was still held",
    "world.frames_skipped_late": "frame times that passed while the world could not run in time (never captured: "
    "the world's part of the dropped frames; the rest were captured but the controller was still busy)",
    "world.placement": "where the run's processes ran: the CPUs of the controller, the world and the recorder, and "
    "the recorder's lower priority (`--placement`, docs/realtime.md)",
    "world.acquisition_ms": "paced: from the capture of frame 0 (the acquisition frame, published before the "
    "world's clock started) to the command answering it, which started the clock: frame j >= 1 was due j periods "
    "after (ms; null in lock-step; docs/realtime.md)",
    "world.watchdog_trips": "times the world's watchdog commanded zero velocity (no fresh command in time)",
    "world.watchdog_periods": "the watchdog's limit, in frame periods (`safety.watchdog_periods`)",
    "point_behind_camera": "a target point went behind the camera in some frame (`min_border_margin_px` is then "
                           "over the frames with every point in front)",
}

_READ = {
    "read": "what the replay could read of the recording",
    "read.path": "the file",
    "read.file_size": "its size (bytes)",
    "read.complete": "every record was read",
    "read.bytes_read": "bytes read intact",
    "read.stopped_at": "byte offset where reading stopped (null: it did not)",
    "read.error": "why reading stopped (empty: it did not)",
    "read.chunks": "chunks read intact",
    "read.messages": "messages read intact, per topic",
    "read.frames": "frames read",
    "read.last_frame": "the last frame read (index)",
    "read.last_t": "its time (s)",
    "read.incomplete_frames": "frames that lack some of their messages (cut by the end of the readable data)",
    "read.warning": "damage that lost no message (e.g. a truncated summary section)",
    "read.damages": "every damaged region: `{kind, offset, resumed_at, reason}` (`resumed_at` null: nothing read "
                    "after it; layout 1.2)",
    "read.messages_lost": "messages the damage lost, from the summary's statistics (null: unknown; layout 1.2)",
    "read.frames_lost": "frames the damage lost, from the gaps in the frame numbers and the run summary's count "
                        "(null: unknown; layout 1.2)",
}

#: Per schema: field -> meaning.
FIELD_DOCS: dict[str, dict[str, str]] = {
    "vsp.Features": {
        "indices": "index of each measured point into the target's points (4 per tag, in the tags' order)",
        "tag_ids": "the AprilTag ids detected",
        "uv": "the measured points (px, pixel centres at integers), in `indices` order",
        "uv_star": "the desired points (px), in the same order",
        "tracker_path": "how the frame was searched: `full`, `roi` (around the previous detection), `ideal`",
    },
    "vsp.Error": {
        "error": "the law's task error e (its own features and units: normalized coordinates for IBVS, (t, theta-u) "
                 "for PBVS, ...)",
        "norm": "\\|e\\|",
        "max_px": "largest \\|s - s*\\| over the measured points (px); null when nothing was measured",
    },
    "vsp.Command": {
        "velocity": "the screw sent (vx, vy, vz in m/s, wx, wy, wz in rad/s), camera frame; zero when converged, "
                    "lost or refused",
        "status": "the law's status: `ok`, or why it refused (`singular`, `target_lost`, ...)",
        "condition_number": "condition number of the inverted interaction matrix (null when none was inverted)",
        "law": "the law that computed it",
        "outcome": "what the step made of the frame: `continue`, `converged`, `target_lost`, `singular`, ... "
                   "(layout 1.1)",
    },
    "vsp.Timing": {
        "stages_ms": "the frame's time in each stage (ms; see *Stage times and latency*)",
        _STAGE_KEY: "one stage (ms; null when it did not run)",
        "latency_ms": "frame capture to command sent (ms)",
        "dropped_before": "frames dropped since the previous processed one",
        "dropped_total": "frames dropped so far",
        "queue_frames": "recording queue depth when the frame was handed over",
        "writer_lag_ms": "hand-over to the writer starting on the frame (ms; null until known)",
        "writer_ms": "time the writer took for the frame (ms; null until known)",
    },
    "vsp.Scenario": {
        "scenario": "the scenario, every key (`Scenario.to_dict()`; keys and meanings: [scenario.md](scenario.md))",
        "vsp_version": "the vsp that ran it",
        "overrides": "a replay's scenario (`/replay/scenario`): the keys the what-if changed",
        "replay_of": "a replay's scenario: the recording replayed",
    },
    "vsp.Summary": _SUMMARY,
    "vsp.Plan": {
        "target": "`known` (Y_i from the poses) or `planar` (from the homography, t known up to d*)",
        "t_start": "frame time at which the plan starts (s)",
        "duration_s": "time the planned trajectories take (s)",
        "dt": "time step of the planned samples (s)",
        "planning_time_ms": "time the planner took (ms)",
        "steps": "planner steps",
        "repulsive_steps": "steps where the image-border repulsion acted",
        "margin_px": "`planning.margin_px`: planned points stay this far inside the image",
        "min_margin_px": "smallest distance of a planned point to the image border (px)",
        "Y_initial": "the planner's start configuration Y_i = (t, theta-u) of the camera in the desired camera frame "
                     "([planning.md](planning.md))",
        "t": "the samples' times (s, from `t_start`)",
        "uv": "the planned pixels s*(t): per sample, one [u, v] per target point",
    },
    "vsp.Tracking": {
        "phase": "`tracking` (following s*(t)) or `final` (servoing on the final s*)",
        "t_plan": "time along the plan (s)",
        "indices": "the points measured, as in `/vsp/features`",
        "uv_planned": "s*(t) of those points (px)",
        "error_px": "s - s*(t) of those points (px)",
        "max_px": "largest \\|s - s*(t)\\| (px)",
    },
    "vsp.ReplaySummary": {
        "status": "where the replayed configuration would have stopped (`first_stop.outcome`), else "
                  "`max_iterations`",
        "iterations": "frames replayed",
        "recording": "the recording replayed",
        "law": "the replayed law",
        "overrides": "the what-if changes (empty: a plain replay)",
        "what_if": "overrides were given",
        "frames_replayed": "frames that went through the pipeline again",
        "commands_compared": "of those, frames with a recorded command to compare with",
        "identical": "every recomputed velocity equals the recorded one bit for bit",
        "matches": "every recomputed velocity is within `tolerance` x `velocity_scale` of the recorded one",
        "tolerance": "the comparison's tolerance, relative to `velocity_scale` (`--tolerance`, default 1e-12)",
        "velocity_scale": "the run's largest recorded \\|v\\| component",
        "max_diff": "the largest \\|replayed - recorded\\| over every frame and component",
        "max_diff_relative": "`max_diff` / `velocity_scale` (null when the scale is 0)",
        "max_diff_frame": "the frame of `max_diff` (null: no difference)",
        "max_diff_component": "its component (`vx` .. `wz`)",
        "max_abs_diff": "per component (vx .. wz), the largest \\|replayed - recorded\\| (m/s, rad/s)",
        "first_differing_frame": "first frame whose velocity differs in any bit (null: none)",
        "first_frame_beyond_tolerance": "first frame whose velocity differs by more than the tolerance (null: none)",
        "features_compared": "frames whose recorded features were compared",
        "features_identical": "the measured features (indices and pixels) are the recorded ones, bit for bit",
        "first_features_differing_frame": "first frame whose features differ (null: none)",
        "goal_identical": "the desired features taught again equal the recorded `uv_star` (null: not compared)",
        "outcomes": "how many frames ended with each outcome (`continue`, `converged`, ...)",
        "first_stop": "where the replayed configuration would have stopped the robot (null: nowhere)",
        "first_stop.frame": "the frame",
        "first_stop.outcome": "the outcome there",
        "first_stop.reason": "its detail",
        "complete": "the whole recording was read",
        **_READ,
        "out": "the file the replay wrote (this one)",
        "wall_s": "the replay's wall time (s)",
        "frames_per_s": "frames replayed per second",
        "realtime_factor": "`frames_per_s` over the recording's frame rate",
        "recorded_vsp_version": "the vsp that recorded",
        "vsp_version": "the vsp that replayed",
        "notes": "what the reader should know (another vsp version, re-simulated ground truth, damage)",
    },
}

#: Per Foxglove message (full name): field -> what vsp writes there.
PROTO_DOCS: dict[str, dict[str, str]] = {
    "foxglove.RawImage": {
        "timestamp": "the frame's capture time (as the message's `log_time`)",
        "frame_id": "`camera`",
        "width": "image width (px)",
        "height": "image height (px)",
        "encoding": "`mono8`",
        "step": "bytes per row (= width)",
        "data": "the grey levels, row by row",
    },
    "foxglove.CameraCalibration": {
        "timestamp": "the frame's capture time",
        "frame_id": "`camera`",
        "width": "image width (px)",
        "height": "image height (px)",
        "distortion_model": "`plumb_bob`",
        "D": "five zeros (no distortion)",
        "K": "the true intrinsics [px, 0, u0, 0, py, v0, 0, 0, 1]",
        "R": "identity",
        "P": "[px, 0, u0, 0, 0, py, v0, 0, 0, 0, 1, 0]",
    },
    "foxglove.ImageAnnotations": {
        "timestamp": "the frame's capture time",
        "circles": "not used",
        "points": "detected corners (green points), desired features (red points), planned paths (blue line "
                  "strips, law `planned`)",
        "texts": "not used",
        "metadata": "not used",
    },
    "foxglove.PointsAnnotation": {
        "timestamp": "the frame's capture time",
        "type": "`POINTS` (corners, desired features) or `LINE_STRIP` (a planned path)",
        "points": "the pixels (x = u, y = v)",
        "outline_color": "green (detected), red (desired), blue (planned)",
        "outline_colors": "not used",
        "fill_color": "not used",
        "thickness": "6 px for points, 1.5 px for paths",
        "metadata": "not used",
    },
    "foxglove.FrameTransform": {
        "timestamp": "the frame's capture time",
        "parent_frame_id": "`world` (`/tf/camera`) or `camera` (`/tf/target`, `/tf/target_estimated`)",
        "child_frame_id": "`camera`, `target` or `target_estimated`",
        "translation": "the child's origin in the parent frame (m): ViSP's parentMchild translation",
        "rotation": "parentMchild's rotation as a unit quaternion (x, y, z, w), w >= 0",
    },
}

"""Topic names, frame ids and schema names of a vsp recording (documented in docs/recording.md)."""

from __future__ import annotations

IMAGE = "/camera/image"  # foxglove.RawImage, mono8
CALIBRATION = "/camera/calibration"  # foxglove.CameraCalibration (true intrinsics)
ANNOTATIONS = "/camera/annotations"  # foxglove.ImageAnnotations: detected corners, desired features
TF_CAMERA = "/tf/camera"  # foxglove.FrameTransform world -> camera (ground truth wMc)
TF_TARGET = "/tf/target"  # foxglove.FrameTransform camera -> target (ground truth cMo)
TF_TARGET_ESTIMATED = "/tf/target_estimated"  # foxglove.FrameTransform camera -> target_estimated (vpPose cMo)
FEATURES = "/vsp/features"  # JSON: measured and desired points
ERROR = "/vsp/error"  # JSON: task error
COMMAND = "/vsp/command"  # JSON: velocity screw sent to the robot
TIMING = "/vsp/timing"  # JSON: per-stage timing, latency, drops, writer queue
SCENARIO = "/vsp/scenario"  # JSON: the scenario, once at the start
SUMMARY = "/vsp/summary"  # JSON: the run summary, once at the end
PLAN = "/vsp/plan"  # JSON: law "planned": the planned image trajectories, once when planned
TRACKING = "/vsp/tracking"  # JSON: law "planned": s*(t) and the tracking error s - s*(t) (px), per frame

FRAME_WORLD = "world"
FRAME_CAMERA = "camera"
FRAME_TARGET = "target"
FRAME_TARGET_ESTIMATED = "target_estimated"

# Messages of every processed frame, all stamped with the frame's capture time (image only when there is one;
# the transforms only when the pose is known).
PER_FRAME = (IMAGE, CALIBRATION, ANNOTATIONS, FEATURES, ERROR, COMMAND, TIMING)

#: What ``vsp replay --out`` adds next to the recorded messages (same layout as their ``/vsp/*`` namesakes, but
#: the summary, which is the replay's result).
REPLAY_FEATURES = "/replay/features"
REPLAY_ERROR = "/replay/error"
REPLAY_COMMAND = "/replay/command"
REPLAY_TRACKING = "/replay/tracking"
REPLAY_SCENARIO = "/replay/scenario"
REPLAY_SUMMARY = "/replay/summary"

#: The topics of one recording source by role: what ``vsp run`` records, or what ``vsp replay --out`` adds.
SOURCE_TOPICS: dict[str, dict[str, str]] = {
    "recorded": {
        "features": FEATURES, "command": COMMAND, "error": ERROR, "tracking": TRACKING, "scenario": SCENARIO,
        "summary": SUMMARY,
    },
    "replay": {
        "features": REPLAY_FEATURES, "command": REPLAY_COMMAND, "error": REPLAY_ERROR, "tracking": REPLAY_TRACKING,
        "scenario": REPLAY_SCENARIO, "summary": REPLAY_SUMMARY,
    },
}

#: The JSON schema (by name, see :mod:`vsp.layout.schemas`) of every JSON topic.
JSON_SCHEMA_OF: dict[str, str] = {
    FEATURES: "vsp.Features",
    ERROR: "vsp.Error",
    COMMAND: "vsp.Command",
    TIMING: "vsp.Timing",
    SCENARIO: "vsp.Scenario",
    SUMMARY: "vsp.Summary",
    PLAN: "vsp.Plan",
    TRACKING: "vsp.Tracking",
    REPLAY_FEATURES: "vsp.Features",
    REPLAY_ERROR: "vsp.Error",
    REPLAY_COMMAND: "vsp.Command",
    REPLAY_TRACKING: "vsp.Tracking",
    REPLAY_SCENARIO: "vsp.Scenario",
    REPLAY_SUMMARY: "vsp.ReplaySummary",
}

#: The protobuf message (by full name) of every Foxglove topic.
PROTO_SCHEMA_OF: dict[str, str] = {
    IMAGE: "foxglove.RawImage",
    CALIBRATION: "foxglove.CameraCalibration",
    ANNOTATIONS: "foxglove.ImageAnnotations",
    TF_CAMERA: "foxglove.FrameTransform",
    TF_TARGET: "foxglove.FrameTransform",
    TF_TARGET_ESTIMATED: "foxglove.FrameTransform",
}

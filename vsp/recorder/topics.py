"""Topic names of a vsp recording (documented in README.md and docs/recording.md)."""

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

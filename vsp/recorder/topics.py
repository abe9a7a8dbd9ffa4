"""Topic names of a vsp recording (documented in README.md and docs/recording.md)."""

IMAGE = "/camera/image"  # foxglove.RawImage, mono8
CALIBRATION = "/camera/calibration"  # foxglove.CameraCalibration (true intrinsics)
ANNOTATIONS = "/camera/annotations"  # foxglove.ImageAnnotations: detected corners, desired features
TF_CAMERA = "/tf/camera"  # foxglove.FrameTransform world -> camera (ground truth wMc)
TF_TARGET = "/tf/target"  # foxglove.FrameTransform camera -> target (ground truth cMo)
FEATURES = "/vsp/features"  # JSON: measured and desired points
ERROR = "/vsp/error"  # JSON: task error
COMMAND = "/vsp/command"  # JSON: velocity screw sent to the robot
TIMING = "/vsp/timing"  # JSON: per-stage timing
SCENARIO = "/vsp/scenario"  # JSON: the scenario, once at the start
SUMMARY = "/vsp/summary"  # JSON: the run summary, once at the end

FRAME_WORLD = "world"
FRAME_CAMERA = "camera"
FRAME_TARGET = "target"

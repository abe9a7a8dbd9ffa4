"""After-the-fact analysis of recordings: reading them back, trajectory tables and CSV files, figures."""

from vsp.analysis.recording import (
    MissingChannels,
    ReadReport,
    Recording,
    RecordingError,
    iter_frames,
    iter_images,
    iter_messages,
    load_recording,
)
from vsp.analysis.trajectories import feature_table, pose_table, read_csv, to_dataframe, write_csv

__all__ = [
    "MissingChannels",
    "ReadReport",
    "Recording",
    "RecordingError",
    "feature_table",
    "iter_frames",
    "iter_images",
    "iter_messages",
    "load_recording",
    "pose_table",
    "read_csv",
    "to_dataframe",
    "write_csv",
]

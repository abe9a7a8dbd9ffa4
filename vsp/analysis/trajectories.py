"""Image-plane trajectories and camera poses of a recording, as column tables (numpy arrays) and CSV files.

For notebooks::

    from vsp.analysis import load_recording, feature_table, pose_table
    rec = load_recording("run.mcap")
    points = feature_table(rec)          # dict of equal-length numpy columns, one row per frame and point
    poses = pose_table(rec)              # one row per frame
    to_dataframe(points)                 # a pandas DataFrame, when pandas is installed

Column meanings and units are in ``docs/replay.md``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vsp.analysis.recording import MissingChannels, Recording
from vsp.geometry import thetau_from_rotation
from vsp.layout import topics

Table = dict[str, NDArray[Any]]

FEATURE_COLUMNS = ("t", "frame", "tag_id", "corner", "u", "v", "u_star", "v_star")
PLAN_COLUMNS = ("u_plan", "v_plan")
POSE_COLUMNS = (
    "t",
    "frame",
    "wMc_tx",
    "wMc_ty",
    "wMc_tz",
    "wMc_tux_rad",
    "wMc_tuy_rad",
    "wMc_tuz_rad",
    "cMo_tx",
    "cMo_ty",
    "cMo_tz",
    "cMo_tux_rad",
    "cMo_tuy_rad",
    "cMo_tuz_rad",
    "vx",
    "vy",
    "vz",
    "wx",
    "wy",
    "wz",
)


def feature_table(rec: Recording) -> Table:
    """One row per frame and measured point: ``t, frame, tag_id, corner, u, v, u_star, v_star`` (pixels), plus
    ``u_plan, v_plan`` (the planned s*(t)) when the recording has a plan. Rows are sorted by frame, then point.
    Points not measured in a frame have no row there."""
    k, i = np.nonzero(rec.seen)  # row-major: by frame, then by point index
    table: Table = {
        "t": rec.t[k],
        "frame": rec.frame[k],
        "tag_id": rec.point_tag_id[i],
        "corner": rec.point_corner[i],
        "u": rec.uv[k, i, 0],
        "v": rec.uv[k, i, 1],
        "u_star": rec.uv_star[k, i, 0],
        "v_star": rec.uv_star[k, i, 1],
    }
    if rec.uv_plan is not None:
        table["u_plan"] = rec.uv_plan[k, i, 0]
        table["v_plan"] = rec.uv_plan[k, i, 1]
    return table


def _pose_columns(M: NDArray[np.float64], prefix: str) -> Table:
    n = len(M)
    t = M[:, :3, 3]
    tu = np.full((n, 3), np.nan)
    ok = np.all(np.isfinite(M.reshape(n, -1)), axis=1)
    for j in np.nonzero(ok)[0]:
        tu[j] = thetau_from_rotation(M[j, :3, :3])
    return {
        f"{prefix}_tx": t[:, 0],
        f"{prefix}_ty": t[:, 1],
        f"{prefix}_tz": t[:, 2],
        f"{prefix}_tux_rad": tu[:, 0],
        f"{prefix}_tuy_rad": tu[:, 1],
        f"{prefix}_tuz_rad": tu[:, 2],
    }


def pose_table(rec: Recording) -> Table:
    """One row per frame: ``t, frame``, the camera pose wMc (world = initial camera; m, theta-u in rad), the
    target pose cMo (m, rad), both ground truth, and the velocity screw sent ``vx, vy, vz`` (m/s), ``wx, wy, wz``
    (rad/s), camera frame.

    Raises
    ------
    MissingChannels
        When the recording has no ``/tf/camera`` or no ``/vsp/command`` (a camera without ground truth).
    """
    missing = [c for c in (topics.TF_CAMERA, topics.TF_TARGET, topics.COMMAND) if c not in rec.header.channels]
    if missing:
        raise MissingChannels(rec.path, missing, rec.header.channels, "the pose table")
    table: Table = {"t": rec.t, "frame": rec.frame}
    table.update(_pose_columns(rec.wMc, "wMc"))
    table.update(_pose_columns(rec.cMo_true, "cMo"))
    for j, name in enumerate(("vx", "vy", "vz", "wx", "wy", "wz")):
        table[name] = rec.velocity[:, j]
    return table


def _cell(x: Any) -> str:
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return repr(x) if math.isfinite(x) else ""
    return str(x)


def write_csv(table: Table, path: str | Path) -> int:
    """Write ``table`` as CSV with a header; floats in shortest round-trip form, NaN as an empty cell.

    Returns
    -------
    int
        The number of rows written.
    """
    names = list(table)
    columns = [table[n].tolist() for n in names]
    n = len(columns[0]) if columns else 0
    with open(path, "w", encoding="utf-8", newline="") as f:
        f.write(",".join(names) + "\n")
        for row in zip(*columns, strict=False):
            f.write(",".join(_cell(x) for x in row) + "\n")
    return n


def read_csv(path: str | Path) -> Table:
    """Read back a table written by :func:`write_csv` (float columns; ``frame``, ``tag_id``, ``corner`` as int)."""
    with open(path, encoding="utf-8") as f:
        names = f.readline().strip().split(",")
        rows = [line.rstrip("\n").split(",") for line in f if line.strip()]
    table: Table = {}
    for j, name in enumerate(names):
        values = [r[j] for r in rows]
        if name in ("frame", "tag_id", "corner"):
            table[name] = np.asarray([int(v) for v in values], dtype=np.int64)
        else:
            table[name] = np.asarray([float(v) if v else np.nan for v in values], dtype=float)
    return table


def to_dataframe(table: Table) -> Any:
    """The table as a pandas DataFrame (pandas is optional: ImportError with a hint when it is missing)."""
    try:
        import pandas as pd
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError("to_dataframe needs pandas (pip install pandas); the tables are plain numpy otherwise") from e
    return pd.DataFrame(table)

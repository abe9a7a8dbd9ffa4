"""Reading a vsp recording (MCAP) back: one linear pass over the file, tolerant of truncated and corrupted files.

The file is read record by record (:mod:`vsp.analysis.mcap_scan`: chunks decompressed and CRC-checked one at a
time), so a file cut short by a killed run, or damaged in the middle, yields every message of the chunks before the
damage; :class:`ReadReport` says what was read and where reading stopped. The same pass serves complete files (a
seeking reader would decompress every chunk anyway: every chunk holds features).

Two levels:

- :func:`iter_messages` / :func:`iter_frames`: streaming, for replay (images decoded only when asked for);
- :func:`load_recording`: the whole run as numpy arrays (:class:`Recording`), without decoding any image.

Frames are grouped by timestamp: the recorder stamps every message of one frame with that frame's time, and
writes the frames in order.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.records import Channel, Message, Schema
from numpy.typing import NDArray

from vsp.analysis.mcap_scan import MAGIC as MCAP_MAGIC
from vsp.analysis.mcap_scan import ScanState, scan
from vsp.layout import topics
from vsp.layout.foxglove import PayloadError, decode_image, decode_transform
from vsp.layout.payloads import CommandRecord, ErrorRecord, FeaturesRecord, TrackingRecord
from vsp.layout.version import LayoutVersionError, check_layout

log = logging.getLogger(__name__)

Array = NDArray[np.float64]

#: The topics of one recording source: what ``vsp run`` records, or what ``vsp replay --out`` adds next to it.
SOURCE_TOPICS = topics.SOURCE_TOPICS


class RecordingError(ValueError):
    """A file that cannot be used as a vsp recording; the message names the file and the problem."""


class MissingChannels(RecordingError):
    """The recording lacks channels a task needs."""

    def __init__(self, path: str | Path, missing: Iterable[str], present: Iterable[str], task: str) -> None:
        self.missing = sorted(missing)
        self.present = sorted(present)
        super().__init__(
            f"{path}: {task} needs channel(s) {', '.join(self.missing)}, which the recording does not have "
            f"(present: {', '.join(self.present) or 'none'})"
        )


@dataclass
class ReadReport:
    """What one pass over a recording could read.

    Attributes
    ----------
    path:
        The file.
    file_size:
        Its size in bytes.
    complete:
        True when the whole data section was read intact, up to the footer: nothing was lost.
    bytes_read:
        Offset up to which the records were read intact.
    stopped_at:
        Offset of the record where reading stopped (None when complete).
    error:
        Why reading stopped ("" when complete), e.g. ``"truncated: the file ends inside a Chunk record"``.
    chunks:
        Chunks read intact.
    messages:
        Messages read intact, per topic.
    frames:
        Frames read (filled by the frame-level readers); ``last_frame`` / ``last_t`` the last one's index and time.
    incomplete_frames:
        Frame indices that lack some of their messages (a frame cut by the end of the readable data).
    warning:
        Damage that lost no message (e.g. a truncated summary section, which is only an index).
    """

    path: str
    file_size: int
    complete: bool = False
    bytes_read: int = 0
    stopped_at: int | None = None
    error: str = ""
    chunks: int = 0
    messages: dict[str, int] = field(default_factory=dict)
    frames: int = 0
    last_frame: int | None = None
    last_t: float | None = None
    incomplete_frames: list[int] = field(default_factory=list)
    warning: str = ""

    @property
    def lost(self) -> bool:
        """True when part of the file could not be read."""
        return not self.complete

    def describe(self) -> str:
        """One or two lines for people."""
        what = f"{self.frames} frame(s)"
        if self.last_frame is not None:
            what += f" (last: frame {self.last_frame}, t = {self.last_t:.3f} s)"
        if self.complete:
            line = f"{self.path}: read {what}, {sum(self.messages.values())} messages; the data is complete"
            return line + (f" ({self.warning})" if self.warning else "")
        unread = self.file_size - self.bytes_read
        line = (
            f"{self.path}: read {what}, {sum(self.messages.values())} messages in {self.chunks} chunk(s); "
            f"stopped at byte {self.stopped_at} of {self.file_size} ({unread} bytes not read): {self.error}"
        )
        if self.incomplete_frames:
            line += f"; frame(s) {', '.join(map(str, self.incomplete_frames))} incomplete"
        return line

    def to_json(self) -> dict[str, Any]:
        return {
            "path": self.path,
            "file_size": self.file_size,
            "complete": self.complete,
            "bytes_read": self.bytes_read,
            "stopped_at": self.stopped_at,
            "error": self.error,
            "chunks": self.chunks,
            "messages": dict(self.messages),
            "frames": self.frames,
            "last_frame": self.last_frame,
            "last_t": self.last_t,
            "incomplete_frames": list(self.incomplete_frames),
            "warning": self.warning,
        }


@dataclass(frozen=True)
class RawMessage:
    """One message as stored: its channel, schema (None if schemaless) and mcap record."""

    channel: Channel
    schema: Schema | None
    message: Message

    @property
    def topic(self) -> str:
        return self.channel.topic

    @property
    def log_time(self) -> int:
        return self.message.log_time

    @property
    def data(self) -> bytes:
        return self.message.data


def _open_checked(path: str | Path) -> tuple[Path, int]:
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such recording")
    if p.is_dir():
        raise RecordingError(f"{p}: is a directory, not a recording")
    size = p.stat().st_size
    with open(p, "rb") as f:
        head = f.read(len(MCAP_MAGIC))
    if len(head) < len(MCAP_MAGIC):
        raise RecordingError(f"{p}: not an MCAP file ({size} bytes, shorter than the MCAP magic)")
    if head != MCAP_MAGIC:
        raise RecordingError(f"{p}: not an MCAP file (it does not start with the MCAP magic)")
    return p, size


def iter_messages(
    path: str | Path,
    report: ReadReport | None = None,
    topics_wanted: Iterable[str] | None = None,
    metadata: dict[str, dict[str, str]] | None = None,
    topics_skipped: Iterable[str] | None = None,
) -> Iterator[RawMessage]:
    """Every intact message of the recording, in file order.

    Parameters
    ----------
    path:
        The MCAP file.
    report:
        Filled while reading (see :class:`ReadReport`); when the file is truncated or corrupted, iteration ends at
        the damage and ``report.error`` says why.
    topics_wanted, topics_skipped:
        Only these topics (None: all) / all but these. Chunks are decompressed anyway; unwanted messages are not
        even copied out (they are counted in ``report.messages``).
    metadata:
        Filled with the file's metadata records (name -> key/value map).

    Raises
    ------
    RecordingError
        When the file is not MCAP at all.
    """
    p, size = _open_checked(path)
    if report is None:
        report = ReadReport(str(p), size)
    report.path, report.file_size = str(p), size
    wanted = None if topics_wanted is None else frozenset(topics_wanted)
    skipped = frozenset(topics_skipped or ())
    state = ScanState()

    def accept(channel: Channel) -> bool:
        return (wanted is None or channel.topic in wanted) and channel.topic not in skipped

    try:
        for schema, channel, message in scan(str(p), state, report.messages, accept, metadata):
            yield RawMessage(channel, schema, message)
    finally:
        report.bytes_read = state.bytes_read
        report.chunks = state.chunks
        report.complete = state.data_end
        report.warning = state.warning
        if state.damage is not None:
            report.stopped_at = state.damage.offset
            report.error = str(state.damage)
        elif not state.data_end:
            report.stopped_at = state.bytes_read
        if report.warning:
            log.info("%s: %s", p, report.warning)


# ----------------------------------------------------------------------------------------------------------------
# Message decoding


def decode_json(raw: RawMessage, path: str) -> dict[str, Any]:
    """The JSON payload of a vsp message, with a clear error when it is not JSON."""
    try:
        obj = json.loads(raw.data)
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise RecordingError(f"{path}: message on {raw.topic} at t = {raw.log_time} ns is not valid JSON ({e})") from e
    if not isinstance(obj, dict):
        raise RecordingError(f"{path}: message on {raw.topic} at t = {raw.log_time} ns is not a JSON object")
    return obj


# ----------------------------------------------------------------------------------------------------------------
# Frames


@dataclass
class RecordedFrame:
    """Everything recorded about one frame.

    Attributes
    ----------
    index, t, t_ns:
        Frame number and time (s, as the law saw it; ns, the messages' timestamp).
    image:
        The frame (decoded only when asked for), or None.
    features, command, error, tracking:
        The JSON payloads of ``/vsp/features``, ``/vsp/command``, ``/vsp/error``, ``/vsp/tracking`` (law
        ``planned``: s*(t)); None when missing.
    cMo_true, wMc:
        Ground truth from ``/tf/target`` and ``/tf/camera`` (None when missing).
    messages:
        Every raw message of the frame, in file order (for copying into another file).
    """

    index: int
    t: float
    t_ns: int
    image: NDArray[np.uint8] | None = None
    features: dict[str, Any] | None = None
    command: dict[str, Any] | None = None
    error: dict[str, Any] | None = None
    tracking: dict[str, Any] | None = None
    cMo_true: Array | None = None
    wMc: Array | None = None
    has_image: bool = False
    messages: list[RawMessage] = field(default_factory=list)


@dataclass
class RecordingHeader:
    """What a recording says about itself: the scenario it ran, vsp's version, the channels, the metadata."""

    scenario: dict[str, Any] | None = None
    vsp_version: str | None = None
    summary: dict[str, Any] | None = None
    channels: dict[str, str] = field(default_factory=dict)  # topic -> schema name
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    layout_version: str | None = None  # checked once the metadata is read (see vsp.layout.version)
    pre_frame_messages: list[RawMessage] = field(default_factory=list)  # e.g. the scenario message
    post_frame_messages: list[RawMessage] = field(default_factory=list)  # e.g. the summary message


_ONCE_TOPICS = {topics.SCENARIO, topics.SUMMARY}


def _check_layout(header: RecordingHeader, path: str) -> None:
    """The recording's layout version, refused when of another major version (the layout record comes first in a
    vsp file, so it is known before the first frame)."""
    try:
        header.layout_version = check_layout(header.metadata, path)
    except LayoutVersionError as e:
        raise RecordingError(str(e)) from None


def iter_frames(
    path: str | Path,
    report: ReadReport,
    header: RecordingHeader,
    images: bool = True,
    keep_messages: bool = False,
    source: str = "recorded",
) -> Iterator[RecordedFrame]:
    """The recording frame by frame.

    Parameters
    ----------
    path:
        The MCAP file.
    report:
        Filled while reading; ``report.frames``/``last_frame`` count the frames yielded.
    header:
        Filled while reading: the scenario as soon as its message is read (it comes before the first frame), the
        summary at the end, the channels seen.
    images:
        Decode ``/camera/image`` into ``RecordedFrame.image`` (else images are skipped, not even copied out).
    keep_messages:
        Keep every raw message in ``RecordedFrame.messages`` (to copy the recording).
    source:
        ``"recorded"`` (what ``vsp run`` wrote) or ``"replay"`` (what ``vsp replay --out`` added).
    """
    names = SOURCE_TOPICS[source]
    once = {names["scenario"], names["summary"]} | _ONCE_TOPICS
    pending: list[RawMessage] = []  # messages of the frame being assembled
    p = str(path)

    def finish(frame_msgs: list[RawMessage]) -> RecordedFrame:
        if header.layout_version is None:
            _check_layout(header, p)
        fr = _assemble(frame_msgs, names, images, p)
        if keep_messages:
            fr.messages = frame_msgs
        if fr.index < 0:  # a frame cut before its features/command: it follows the previous one
            fr.index = (report.last_frame + 1) if report.last_frame is not None else 0
        report.frames += 1
        report.last_frame, report.last_t = fr.index, fr.t
        return fr

    # Images are the bulk of a recording: not even copied out of their chunk unless needed.
    skip = None if (images or keep_messages) else [topics.IMAGE]
    for raw in iter_messages(path, report, topics_skipped=skip, metadata=header.metadata):
        topic = raw.topic
        if topic not in header.channels:
            header.channels[topic] = raw.schema.name if raw.schema is not None else ""
        if topic in once:
            obj = decode_json(raw, p)
            if topic == names["scenario"]:
                header.scenario = obj.get("scenario")
                header.vsp_version = obj.get("vsp_version")
            elif topic == names["summary"]:
                header.summary = obj
            # Written once, before the first frame (scenario) or after the last (summary), sharing their stamps.
            if topic in (topics.SUMMARY, names["summary"]):
                header.post_frame_messages.append(raw)
            else:
                header.pre_frame_messages.append(raw)
            continue
        if pending and raw.log_time != pending[0].log_time:
            yield finish(pending)
            pending = []
        pending.append(raw)
    if pending:
        yield finish(pending)
    if header.layout_version is None:
        _check_layout(header, p)
    for topic in report.messages:  # skipped topics too
        header.channels.setdefault(topic, "")
    if header.scenario is None and "scenario" in header.metadata:
        try:
            header.scenario = json.loads(header.metadata["scenario"].get("toml_json", ""))
            header.vsp_version = header.metadata["scenario"].get("vsp_version")
        except json.JSONDecodeError:
            pass


def _transform(raw: RawMessage, path: str) -> Array:
    try:
        return decode_transform(raw.data)
    except PayloadError as e:
        raise RecordingError(f"{path}: the transform on {raw.topic} at t = {raw.log_time} ns: {e}") from e


def _assemble(msgs: list[RawMessage], names: dict[str, str], images: bool, path: str) -> RecordedFrame:
    """One frame out of the messages sharing a timestamp."""
    features = command = error = tracking = None
    cMo = wMc = None
    image_data: bytes | None = None
    for raw in msgs:
        topic = raw.topic
        if topic == names["features"]:
            features = decode_json(raw, path)
        elif topic == names["command"]:
            command = decode_json(raw, path)
        elif topic == names["error"]:
            error = decode_json(raw, path)
        elif topic == names["tracking"]:
            tracking = decode_json(raw, path)
        elif topic == topics.TF_TARGET:
            cMo = _transform(raw, path)
        elif topic == topics.TF_CAMERA:
            wMc = _transform(raw, path)
        elif topic == topics.IMAGE:
            image_data = raw.data
    t_ns = msgs[0].log_time
    index: int | None = None
    t: float | None = None
    for obj in (features, command, error):
        if obj is not None and "frame" in obj:
            index = int(obj["frame"])
            t = float(obj["t"]) if "t" in obj else None
            break
    if index is None:
        index = -1  # resolved by the caller from neighbours; a frame with only an image (cut off) is rare
    if t is None:
        t = t_ns * 1e-9
    fr = RecordedFrame(index=index, t=t, t_ns=t_ns, features=features, command=command, error=error,
                       tracking=tracking, cMo_true=cMo, wMc=wMc, has_image=image_data is not None)
    if images and image_data is not None:
        try:
            fr.image = decode_image(image_data)
        except Exception as e:  # noqa: BLE001  (protobuf DecodeError and friends)
            raise RecordingError(f"{path}: the image at t = {t_ns} ns does not decode ({e})") from e
    return fr


# ----------------------------------------------------------------------------------------------------------------
# The whole run as arrays


@dataclass
class Recording:
    """A recording as numpy arrays, one row per frame (frames that have a ``/vsp/features`` message).

    Points are the target's model points (``n_points`` = 4 x tags, the scenario's order: tag position * 4 + corner);
    a point not measured in a frame is NaN there.

    Attributes
    ----------
    path, report, header:
        The file, what could be read, what it says about itself.
    frame, t:
        (n,) frame numbers and times (s).
    point_tag_id, point_corner:
        (N,) tag id and corner (0..3, AprilTag order) of every point.
    uv, uv_star:
        (n, N, 2) measured and desired pixels.
    uv_plan:
        (n, N, 2) the planned features s*(t) (law ``planned``, from ``/vsp/tracking``), else None.
    tracker_path:
        (n,) how each frame was searched (``full``, ``roi``, ``ideal``).
    velocity:
        (n, 6) the screw sent (v, w), camera frame; NaN where the frame's command is missing.
    command_status:
        (n,) the law's status per frame.
    condition_number, error_norm, error_max_px:
        (n,) from ``/vsp/command`` and ``/vsp/error`` (NaN where missing).
    cMo_true, wMc:
        (n, 4, 4) ground truth from ``/tf/target``, ``/tf/camera`` (NaN where missing).
    """

    path: Path
    report: ReadReport
    header: RecordingHeader
    frame: NDArray[np.int64]
    t: Array
    point_tag_id: NDArray[np.int64]
    point_corner: NDArray[np.int64]
    uv: Array
    uv_star: Array
    uv_plan: Array | None
    tracker_path: NDArray[np.str_]
    velocity: Array
    command_status: NDArray[np.str_]
    condition_number: Array
    error_norm: Array
    error_max_px: Array
    cMo_true: Array
    wMc: Array

    @property
    def n_frames(self) -> int:
        return len(self.frame)

    @property
    def n_points(self) -> int:
        return len(self.point_tag_id)

    @property
    def seen(self) -> NDArray[np.bool_]:
        """(n, N) True where the point was measured."""
        return np.isfinite(self.uv[..., 0])

    @property
    def scenario(self) -> dict[str, Any] | None:
        return self.header.scenario

    @property
    def feature_error_px(self) -> Array:
        """(n, N, 2) uv - uv* (NaN where not measured)."""
        return self.uv - self.uv_star


def _point_names(scenario: dict[str, Any] | None, n_points: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    tags = []
    if scenario is not None:
        tags = [int(t["id"]) for t in scenario.get("target", {}).get("tags", [])]
    if len(tags) * 4 < n_points:  # no scenario: name tags by position
        tags = tags + list(range(len(tags), (n_points + 3) // 4))
    idx = np.arange(n_points)
    return np.asarray([tags[i // 4] for i in idx], dtype=np.int64), idx % 4


def load_recording(path: str | Path, source: str = "recorded") -> Recording:
    """Read the whole recording into arrays, without decoding images.

    A truncated or corrupted file gives the frames before the damage; ``Recording.report`` says where reading
    stopped. Frames cut in two by the damage keep what they have (missing values are NaN) and are listed in
    ``report.incomplete_frames``.

    Raises
    ------
    RecordingError
        Not an MCAP file, or not a vsp recording.
    MissingChannels
        No ``/vsp/features`` channel (nothing to extract).
    """
    if source not in SOURCE_TOPICS:
        raise ValueError(f"source must be one of {sorted(SOURCE_TOPICS)}, got {source!r}")
    p = Path(path)
    report = ReadReport(str(p), 0)
    header = RecordingHeader()
    all_frames = list(iter_frames(p, report, header, images=False, source=source))
    frames = [fr for fr in all_frames if fr.features is not None]
    cut = [fr.index for fr in all_frames if fr.features is None]  # e.g. an image whose features were lost
    names = SOURCE_TOPICS[source]
    if names["features"] not in header.channels:
        if report.lost and not frames:
            raise RecordingError(f"no frame could be read: {report.describe()}")
        raise MissingChannels(p, [names["features"]], header.channels, "trajectory extraction")
    n = len(frames)
    n_points = 0
    if header.scenario is not None:
        n_points = 4 * len(header.scenario.get("target", {}).get("tags", []))
    for fr in frames:
        assert fr.features is not None
        fe = FeaturesRecord.read(fr.features)
        n_points = max(n_points, len(fe.uv_star), int(fe.indices.max(initial=-1)) + 1)
    uv = np.full((n, n_points, 2), np.nan)
    uv_star = np.full((n, n_points, 2), np.nan)
    uv_plan = np.full((n, n_points, 2), np.nan)
    has_plan = False
    velocity = np.full((n, 6), np.nan)
    cond = np.full(n, np.nan)
    err_norm = np.full(n, np.nan)
    err_max = np.full(n, np.nan)
    cMo = np.full((n, 4, 4), np.nan)
    wMc = np.full((n, 4, 4), np.nan)
    status: list[str] = []
    paths: list[str] = []
    incomplete: list[int] = []
    for k, fr in enumerate(frames):
        assert fr.features is not None
        f = FeaturesRecord.read(fr.features)
        if len(f.indices) != len(f.uv):
            raise RecordingError(f"{p}: frame {fr.index}: {len(f.indices)} indices but {len(f.uv)} measured points")
        if len(f.indices):
            uv[k, f.indices] = f.uv
        uv_star[k, : len(f.uv_star)] = f.uv_star
        if fr.tracking is not None and "uv_planned" in fr.tracking:
            tr = TrackingRecord.read(fr.tracking)
            pidx = tr.indices if tr.indices is not None else f.indices
            if len(pidx) != len(tr.uv_planned):
                raise RecordingError(
                    f"{p}: frame {fr.index}: {len(pidx)} indices but {len(tr.uv_planned)} planned points"
                )
            uv_plan[k, pidx] = tr.uv_planned
            has_plan = True
        paths.append(f.tracker_path)
        if fr.command is not None:
            c = CommandRecord.read(fr.command)
            velocity[k] = c.velocity
            status.append(c.status)
            cond[k] = c.condition_number
        else:
            status.append("")
        if fr.error is not None:
            e = ErrorRecord.read(fr.error)
            err_norm[k] = e.norm
            err_max[k] = e.max_px
        if fr.cMo_true is not None:
            cMo[k] = fr.cMo_true
        if fr.wMc is not None:
            wMc[k] = fr.wMc
        if fr.command is None or (topics.TF_TARGET in header.channels and fr.cMo_true is None):
            incomplete.append(fr.index)
    report.incomplete_frames = sorted(incomplete + cut)
    report.frames = n
    report.last_frame = frames[-1].index if frames else None
    report.last_t = frames[-1].t if frames else None
    tag_id, corner = _point_names(header.scenario, n_points)
    return Recording(
        path=p,
        report=report,
        header=header,
        frame=np.asarray([fr.index for fr in frames], dtype=np.int64),
        t=np.asarray([fr.t for fr in frames], dtype=float),
        point_tag_id=tag_id,
        point_corner=corner,
        uv=uv,
        uv_star=uv_star,
        uv_plan=uv_plan if has_plan else None,
        tracker_path=np.asarray(paths, dtype=str),
        velocity=velocity,
        command_status=np.asarray(status, dtype=str),
        condition_number=cond,
        error_norm=err_norm,
        error_max_px=err_max,
        cMo_true=cMo,
        wMc=wMc,
    )


def iter_images(path: str | Path, report: ReadReport | None = None) -> Iterator[tuple[int, NDArray[np.uint8]]]:
    """(frame index, image) for every recorded frame that has an image, decoded one at a time."""
    rep = report if report is not None else ReadReport(str(path), 0)
    for fr in iter_frames(path, rep, RecordingHeader(), images=True):
        if fr.image is not None:
            yield fr.index, fr.image

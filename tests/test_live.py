"""The live view: real WebSocket clients speaking Foxglove's protocol get every recorded topic advertised, subscribe,
and receive the run's messages as it goes; a late client still gets the once-published topics; a stalled client
blocks nothing. ``vsp replay --live`` streams a recording at its rate. Bad addresses: one line, exit 2."""

from __future__ import annotations

import base64
import json
import os
import re
import socket
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from mcap.reader import make_reader

from vsp.cli import main
from vsp.layout import topics
from vsp.live.client import SUBPROTOCOLS, FoxgloveClient
from vsp.live.replay import stream_recording
from vsp.live.server import LiveServer, parse_address, start_for_run
from vsp.pipeline.loop import ServoLoop
from vsp.recorder import Recorder
from vsp.recorder.sink import topic_schema

ROOT = Path(__file__).resolve().parent.parent
LAYOUT = ROOT / "docs" / "foxglove-layout.json"
IBVS = ROOT / "recordings" / "ibvs.mcap"


def layout_topics() -> set[str]:
    return set(re.findall(r"/(?:camera|vsp|tf|replay)/[A-Za-z_/]*[A-Za-z_]", LAYOUT.read_text()))


def _recorded(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    out: dict[str, list[tuple[int, bytes]]] = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            out.setdefault(channel.topic, []).append((message.log_time, message.data))
    return out


def _endless(scenario, rate_hz: float, **changes):
    """The scenario at ``rate_hz``, with a goal it never reaches within the test (the run stops on time)."""
    camera = dict(scenario.to_dict()["camera"], rate_hz=rate_hz)
    return scenario.replace(camera=camera, max_iterations=100_000, tolerance_px=1e-9, **changes)


def test_a_paced_30hz_run_streams_every_topic_live_to_foxglove_clients(default_scenario, tmp_path):
    """30 Hz, rendered images, 2 s. Three clients: one subscribed from the start, one that subscribes and then
    stalls (never reads), one that connects after the run has begun. The first receives every processed frame's
    image and command, byte for byte as recorded; the late one still gets the scenario; the stalled one holds up
    neither the run nor the recording; every frame the loop dropped falls in a stall of the machine (as without a
    client: tests/test_orchestrator.py)."""
    from vsp.source.pacing_probe import FrameTimes, StallWatch, drops_in_stalls

    out = tmp_path / "live.mcap"
    s = _endless(default_scenario, 30.0)
    with start_for_run("127.0.0.1:0") as server:
        early = FoxgloveClient(server.url)
        stalled = FoxgloveClient(server.url, stalled=True)
        assert early.subscribed.wait(10) and stalled.subscribed.wait(10)
        late: list[FoxgloveClient] = []

        def connect_late() -> None:
            while not server.counts.get(topics.COMMAND):  # the scenario went out before the first command
                time.sleep(0.02)
            time.sleep(0.1)
            late.append(FoxgloveClient(server.url, topics={topics.SCENARIO, topics.COMMAND}))

        threading.Thread(target=connect_late, daemon=True).start()
        with Recorder(out) as rec:
            rec.sinks.append(server)
            loop = ServoLoop(s, rec, realtime=True, max_duration_s=2.0)
            times = FrameTimes.attach(loop)
            t0 = time.perf_counter()
            with StallWatch() as watch:
                summary = loop.run()
            wall = time.perf_counter() - t0
        time.sleep(0.5)  # let the early client drain its queue
        for c in (early, stalled, *late):
            c.close()
    assert early.error is None and early.subprotocol in SUBPROTOCOLS
    assert layout_topics() <= set(early.advertised)
    for topic in (topics.IMAGE, topics.COMMAND, topics.SCENARIO):
        ts = topic_schema(topic)
        a = early.advertised[topic]
        assert (a["encoding"], a["schemaName"], a.get("schemaEncoding")) == (ts.message_encoding, ts.name, ts.encoding)
        data = a["schema"].encode() if ts.encoding == "jsonschema" else base64.b64decode(a["schema"])
        assert data == ts.data

    assert summary.status == "max_duration" and wall < 6.0  # 2 s of frames: the stalled client did not hold the run
    recorded = _recorded(out)
    assert len(recorded[topics.COMMAND]) == summary.frames  # nor the recording
    for topic in (topics.IMAGE, topics.COMMAND, topics.FEATURES):
        assert [(t, d) for t, d, _ in early.messages[topic]] == recorded[topic], topic
    img = RawImage.FromString(early.messages[topics.IMAGE][-1][1])
    assert (img.width, img.height, img.encoding) == (640, 480, "mono8")
    assert early.count(topics.SUMMARY) == 1 and early.count(topics.SCENARIO) >= 1
    stamps = [t for t, _, _ in early.messages[topics.COMMAND]]
    spans = [b - a for a, b in zip(stamps, stamps[1:], strict=False)]
    assert min(spans) >= 33_333_332  # one command per camera frame taken, on the camera's clock

    assert stalled.error is None and stalled.count(topics.IMAGE) <= 1  # it read (almost) nothing

    (lc,) = late
    assert lc.error is None and lc.count(topics.SCENARIO) >= 1
    assert lc.messages[topics.SCENARIO][0][1] == recorded[topics.SCENARIO][0][1]
    assert 0 < lc.count(topics.COMMAND) < summary.frames  # it came late, and got the rest live

    index, captured, _ = times.arrays()
    load, cores = os.getloadavg()[0], os.cpu_count() or 1
    if load <= cores:  # a saturated machine drops frames outside what the stall watch sees as stalls
        assert drops_in_stalls(index, captured, 0.5 / 30.0, watch.gaps) == summary.dropped_frames


def test_vsp_run_live_streams_the_run_and_stops_the_server_at_the_end(tmp_path, capsys):
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    client = FoxgloveClient(f"ws://127.0.0.1:{port}", topics={topics.COMMAND, topics.SCENARIO, topics.SUMMARY})
    out = tmp_path / "run.mcap"
    code = main(["run", "default", "--realtime", "--max-duration", "1.5", "--json", "--out", str(out),
                 "--live", f"127.0.0.1:{port}"])
    time.sleep(0.3)
    client.close()
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert code in (0, 1) and summary["status"] == "max_duration"
    assert f"live view at ws://127.0.0.1:{port}" in captured.err
    assert client.error is None and client.closed_by_server and client.count(topics.SUMMARY) == 1
    assert client.count(topics.COMMAND) == len(_recorded(out)[topics.COMMAND]) == summary["frames"]
    with socket.socket() as again:  # the server is gone: the port is free
        again.bind(("127.0.0.1", port))


def test_replay_live_streams_a_recording_at_its_own_rate(tmp_path):
    with LiveServer("127.0.0.1", 0) as server:
        client = FoxgloveClient(server.url, topics={topics.COMMAND, topics.IMAGE, topics.SCENARIO})
        # The recording's channels are advertised before the first message: wait for them, then stream.
        done: dict[str, Any] = {}
        th = threading.Thread(target=lambda: done.update(r=stream_recording(IBVS, server, rate=4.0)))
        th.start()
        assert client.subscribed.wait(10)
        th.join(30)
        time.sleep(0.3)
        client.close()
    result = done["r"]
    recorded = _recorded(IBVS)
    assert result.counts == {t: len(v) for t, v in recorded.items()}
    assert result.seconds >= result.span_s / 4.0 * 0.95  # paced: 8.3 s of recording in about 2.1 s
    assert result.seconds < result.span_s / 4.0 + 2.0
    got = client.messages[topics.COMMAND]
    assert len(got) >= 0.9 * len(recorded[topics.COMMAND])  # subscribed at once: it misses at most the first few
    assert [(t, d) for t, d, _ in got] == recorded[topics.COMMAND][-len(got):]
    arrivals = [r for _, _, r in got]
    assert (arrivals[-1] - arrivals[0]) == pytest.approx((got[-1][0] - got[0][0]) * 1e-9 / 4.0, rel=0.25, abs=0.3)


def test_parse_address_takes_host_and_port():
    assert parse_address("8765") == ("127.0.0.1", 8765)
    assert parse_address("localhost:0") == ("localhost", 0)
    assert parse_address("[::1]:9000") == ("::1", 9000)
    for bad in ("host:", "http", "1:99999", ":80", "[::1]9"):
        with pytest.raises(ValueError):
            parse_address(bad)


@pytest.mark.parametrize("command", [["run", "default", "--max-duration", "1"], ["replay", str(IBVS)]])
def test_a_port_in_use_gets_one_line_exit_2_and_no_recording(command, tmp_path, capsys):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        extra = ["--out", str(tmp_path / "r.mcap")] if command[0] == "run" else []
        assert main([*command, *extra, "--live", f"127.0.0.1:{port}"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"127.0.0.1:{port}" in err and "in use" in err
    assert list(tmp_path.iterdir()) == []


def test_replay_live_refuses_a_damaged_or_non_vsp_file_before_listening(tmp_path, capsys):
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(IBVS.read_bytes()[:300_000])
    other = tmp_path / "other.mcap"
    other.write_text("not a recording")
    for bad in (cut, other):
        assert main(["replay", str(bad), "--live", "127.0.0.1:0"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and bad.name in err and "streaming" not in err


def _recorder_process(address: str, started: Any, go: Any) -> None:
    """What a recorder in its own process does with a sink spec: the factory, then every message it writes."""
    import io

    from vsp.live.server import ADDRESS_ENV, recorder_process_sink
    from vsp.recorder import Recorder

    os.environ[ADDRESS_ENV] = address
    sink = recorder_process_sink({"name": "test"})
    rec = Recorder(io.BytesIO())
    rec.sinks.append(sink)
    started.set()
    go.wait(20)
    rec.write_json(topics.SCENARIO, 0, {"scenario": {"name": "test"}, "vsp_version": "0"})
    for k in range(20):
        rec.write_json(topics.COMMAND, k * 33_333_333, {"frame": k, "t": k / 30, "velocity": [0.0] * 6,
                                                        "status": "ok"})
        time.sleep(0.01)
    time.sleep(0.5)
    rec.close()
    sink.close()


def test_a_live_sink_made_in_a_recorder_process_streams_from_there():
    """The factory the recorder process calls (``vsp.live.server:recorder_process_sink``) starts the server in that
    process, at the address the parent put in the environment; a client in the parent receives what it writes."""
    import multiprocessing as mp

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    ctx = mp.get_context("spawn")
    started, go = ctx.Event(), ctx.Event()
    proc = ctx.Process(target=_recorder_process, args=(f"127.0.0.1:{port}", started, go))
    proc.start()
    try:
        assert started.wait(60)
        client = FoxgloveClient(f"ws://127.0.0.1:{port}", topics={topics.COMMAND, topics.SCENARIO})
        assert client.subscribed.wait(10)
        # "subscribed" is set when the client has sent its subscription; the server takes it in on its own thread,
        # and the protocol acknowledges nothing: give it time to, or the first command can precede it (seen once,
        # 19 of 20, on a loaded machine).
        time.sleep(0.5)
        go.set()
        proc.join(30)
        client.close()
    finally:
        if proc.is_alive():
            proc.kill()
    assert proc.exitcode == 0
    assert client.count(topics.COMMAND) == 20 and client.count(topics.SCENARIO) >= 1
    assert json.loads(client.messages[topics.COMMAND][-1][1])["frame"] == 19


def test_the_recorder_process_sink_factory_needs_the_address(monkeypatch):
    from vsp.live.server import ADDRESS_ENV, LiveError, recorder_process_sink

    monkeypatch.delenv(ADDRESS_ENV, raising=False)
    with pytest.raises(LiveError, match=ADDRESS_ENV):
        recorder_process_sink(None)

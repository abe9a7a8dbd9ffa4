"""A network camera: an MJPEG stream over HTTP on loopback, as IP cameras serve it, taken by `vsp run --camera URL`.

The stream is served by a thread of the test at the camera's own rate (its frames are sent whether or not the loop
takes them); the frames are rendered views of the default target moving from the initial to the desired pose.
"""

from __future__ import annotations

import http.server
import json
import socketserver
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

import cv2
import numpy as np
import pytest

from vsp.analysis import load_recording
from vsp.cli import main
from vsp.geometry import exp_se3, inverse, log_se3
from vsp.scenario import load_scenario
from vsp.scenarios import resolve
from vsp.source.camera import CameraSource
from vsp.source.synthetic import SyntheticCamera


def _servo_views(n: int) -> list[bytes]:
    """n JPEG frames of the camera moving along the geodesic (constant screw) from the default scenario's initial pose
    to 90 % of the way to its desired pose (the goal itself is not reached: the run cannot converge)."""
    s = load_scenario(resolve("default"))
    renderer = SyntheticCamera(s.camera.intrinsics, s.target.model)
    a, b = s.pose.initial.cMo, s.pose.desired.cMo
    screw = log_se3(a @ inverse(b))  # c0Mcd = exp(screw)
    views = []
    for k in range(n):
        cMo = inverse(exp_se3(screw, 0.9 * k / (n - 1))) @ a
        ok, jpeg = cv2.imencode(".jpg", renderer.render(cMo), [cv2.IMWRITE_JPEG_QUALITY, 95])
        assert ok
        views.append(jpeg.tobytes())
    return views


@contextmanager
def mjpeg_camera(frames: list[bytes], rate_hz: float, hang_after: int | None = None) -> Iterator[str]:
    """Serve ``frames`` as multipart/x-mixed-replace at ``rate_hz`` on 127.0.0.1; yields the stream's URL. With
    ``hang_after``, the camera freezes after that many frames: the connection stays open and nothing more is sent
    until the test ends."""
    release = threading.Event()

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:  # noqa: N802 (http.server's name)
            self.send_response(200)
            self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
            self.end_headers()
            t0 = time.perf_counter()
            try:
                for k, jpeg in enumerate(frames):
                    if hang_after is not None and k == hang_after:
                        release.wait(30.0)
                        return
                    due = t0 + k / rate_hz
                    time.sleep(max(0.0, due - time.perf_counter()))
                    self.wfile.write(b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: %d\r\n\r\n" % len(jpeg))
                    self.wfile.write(jpeg + b"\r\n")
            except (BrokenPipeError, ConnectionResetError):
                pass

        def log_message(self, *args: object) -> None:
            pass

    server = socketserver.ThreadingTCPServer(("127.0.0.1", 0), Handler)
    server.daemon_threads = True
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/stream.mjpg"
    finally:
        release.set()
        server.shutdown()
        server.server_close()


def test_vsp_run_servoes_an_mjpeg_network_camera_and_records_every_frame_it_took(tmp_path, capsys):
    """45 frames at 30 Hz: the loop takes them as they come (newest first, gaps counted as drops), computes a command
    on each, and the image error shrinks as the camera's view approaches the desired one; the recording holds one
    image and one command per processed frame and passes `vsp check`."""
    n = 45
    out = tmp_path / "ipcam.mcap"
    with mjpeg_camera(_servo_views(n), 30.0) as url:
        code = main(["run", "default", "--camera", url, "--out", str(out), "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert code == 1 and summary["status"] == "end_of_stream"  # the stream ended; no robot moved the camera
    assert summary["frames"] >= 20  # a 30 Hz stream leaves the loop ample time
    assert summary["frames"] + summary["dropped_frames"] == summary["frames_captured"] <= n
    assert main(["check", str(out)]) == 0
    rec = load_recording(out)
    assert len(rec.frame) == summary["frames"]
    assert np.all(np.diff(rec.frame) >= 1)  # newest frame first: indices only go forward
    assert np.all(np.isfinite(rec.velocity)) and np.abs(rec.velocity[0]).max() > 0
    # The views approach the goal: the image error of the last frame taken (one of the final ones) is a fraction of
    # the first frame's (156 px at the stream's frame 0, 94 px at frame 20; the first frame taken comes after the
    # recorder process has started, 0.5-0.6 s = 15-18 frames into the stream on a loaded machine).
    err = np.linalg.norm(rec.uv - rec.uv_star, axis=2).max(axis=1)
    assert err[0] > 50.0 and err[-1] < 0.3 * err[0]


def test_a_network_camera_that_freezes_stops_the_run_with_an_error_naming_it(tmp_path, capsys):
    """The camera sends 15 frames and then nothing, connection open (a frozen IP camera): after the camera timeout
    (2 s) the run stops with a one-line error naming the camera, the recording holds the frames processed and is
    valid, and the capture thread ends by itself (the driver's read times out a second later)."""
    out = tmp_path / "frozen.mcap"
    with mjpeg_camera(_servo_views(20), 30.0, hang_after=15) as url:
        t0 = time.perf_counter()
        code = main(["run", "default", "--camera", url, "--out", str(out)])
        elapsed = time.perf_counter() - t0
        err = capsys.readouterr().err
        assert code != 0 and "no frame for 2.0 s" in err and url in err
        assert elapsed < 10.0
        assert main(["check", str(out)]) == 0
        rec = load_recording(out)
        assert 1 <= len(rec.frame) <= 15
        alive = [t for t in threading.enumerate() if t.name.startswith("vsp-camera-")]
        deadline = time.perf_counter() + 5.0
        while any(t.is_alive() for t in alive) and time.perf_counter() < deadline:
            time.sleep(0.05)
        assert not any(t.is_alive() for t in alive)


def test_a_camera_url_nobody_serves_is_refused_at_once_with_its_name():
    with pytest.raises(ValueError, match="cannot open"):
        CameraSource("http://127.0.0.1:9/none.mjpg", timeout_s=1.0)
    with pytest.raises(ValueError, match="timeout"):
        CameraSource("http://127.0.0.1:9/none.mjpg", timeout_s=0.0)

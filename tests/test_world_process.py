"""The simulated world as a robot cell: frames on its own clock, the newest command integrated, a watchdog that stops
the robot when the controller stops commanding (SIGKILL, SIGSTOP), and the frame count exact on a simulated clock."""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import signal
import time

import numpy as np
import pytest

from vsp.ipc.mailbox import CommandMailbox
from vsp.ipc.ring import FrameRing
from vsp.robot.simulated import SimulatedRobot
from vsp.scenario import Scenario
from vsp.source.ring import RingSource, SourceFailed
from vsp.world.process import WorldProcess
from vsp.world.simulated_world import World


class _Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _ideal(default_scenario: Scenario, rate_hz: float = 100.0, watchdog: int = 3) -> Scenario:
    return default_scenario.replace(
        features="ideal", camera={**default_scenario.to_dict()["camera"], "rate_hz": rate_hz},
        safety={**default_scenario.to_dict()["safety"], "watchdog_periods": watchdog},
    )


def test_the_watchdog_zeroes_the_velocity_after_k_periods_without_a_fresh_command(default_scenario: Scenario) -> None:
    s = _ideal(default_scenario, rate_hz=100.0, watchdog=3)  # period 10 ms: the watchdog fires after 30 ms
    ring, box = FrameRing.create(4, 0, 0), CommandMailbox.create()
    clock = _Clock()
    stopped_at: list[float] = []
    v = np.array([0.01, 0.0, 0.0, 0.0, 0.0, 0.02])

    def sleep(dt: float) -> None:  # the controller: a command every 10 ms until t = 100.2, then nothing
        clock.t += dt
        if clock.t < 100.2 and box.command_count() < int((clock.t - 100.0) / 0.01) + 1:
            box.send(v, -1, 0.01)
        st = box.state()
        if st.watchdog_engaged and not stopped_at:
            stopped_at.append(clock.t)

    try:
        world = World(s, ring, box, None, t0=clock.t, max_frames=60, clock=clock, sleep=sleep)
        world.run()
        last_command = box.command().sent_wall  # wall clock of the test process, not the simulated one
        assert math.isfinite(last_command)
        assert world.watchdog_trips == 1
        assert len(stopped_at) == 1
        # The last command was read at about t = 100.19-100.20; the stop comes 3 periods later, within a poll (1 ms).
        assert 100.19 + 0.03 <= stopped_at[0] <= 100.20 + 0.03 + 0.0011
        assert np.all(box.state().velocity_now == 0.0)
    finally:
        for x in (ring, box):
            x.unlink()
            x.close()


def test_frames_whose_time_passed_while_the_world_stalled_are_counted_exactly_as_dropped(
    default_scenario: Scenario,
) -> None:
    s = _ideal(default_scenario, rate_hz=100.0)
    ring, box = FrameRing.create(4, 0, 0), CommandMailbox.create()
    clock = _Clock()
    source = RingSource(ring, None, lambda: None, 100.0)
    got: list[int] = []
    # After frame 10 (at +100 ms) the machine stalls 35 ms: the world wakes at +135 ms, when frame 13 is the newest
    # due (+130 ms): it renders 13, and 11 and 12 were never exposed.
    stalls = {10: 0.035, 40: 0.0999, 70: 0.2}

    class _Signal:
        def post(self) -> None:  # the controller takes every frame the world publishes, at once
            frame = source.grab()
            if frame is None:  # the end of the stream (the world's last post)
                return
            got.append(frame.index)
            clock.t += stalls.get(frame.index, 0.0)

        def wait(self, timeout_s: float) -> bool:
            return True

    try:
        world = World(s, ring, box, None, frame_signal=_Signal(), t0=clock.t, max_frames=100, clock=clock,
                      sleep=lambda dt: setattr(clock, "t", clock.t + dt), keep_trace=True)
        world.run()
        dropped = int(np.sum(np.diff(got) - 1))
        # The trace has a row per captured frame: frame 13 was due at +130 ms and the world woke at +135 ms.
        assert world.trace is not None and [int(r[0]) for r in world.trace] == got
        row = {int(r[0]): r for r in world.trace}[13]
        assert row[2] - row[1] == pytest.approx(0.005, abs=1e-9) and row[6] == 2
        # 35 ms: frames 11, 12; 99.9 ms after +400: 41..48 (49 due at +490); 200 ms after +700: 71..89.
        assert dropped == 2 + 8 + 19 == world.skipped == ring.late  # the world's part of the drops, in the ring
        assert got[:12] == list(range(11)) + [13]
        assert len(got) + dropped == 100
    finally:
        source.close()
        for x in (ring, box):
            x.unlink()
            x.close()


def test_no_frame_is_due_before_the_controller_has_answered_the_acquisition_frame(default_scenario: Scenario) -> None:
    s = _ideal(default_scenario, rate_hz=100.0)  # period 10 ms
    ring, box = FrameRing.create(4, 0, 0), CommandMailbox.create()
    clock = _Clock()
    source = RingSource(ring, None, lambda: None, 100.0)
    frames = []
    v = np.array([0.0, 0.0, 0.02, 0.0, 0.0, 0.05])

    class _Controller:
        def post(self) -> None:  # takes every frame at once; frame 0 (the target's acquisition) costs it 57 ms
            frame = source.grab()
            if frame is None:
                return
            frames.append(frame)
            if frame.index == 0:
                clock.t += 0.057
            box.send(v, frame.index, 0.01)

        def wait(self, timeout_s: float) -> bool:
            return True

    try:
        world = World(s, ring, box, None, frame_signal=_Controller(), max_frames=30, clock=clock,
                      sleep=lambda dt: setattr(clock, "t", clock.t + dt))
        world.run()
        assert [f.index for f in frames] == list(range(30))  # 57 ms on frame 0 (5.7 periods) dropped nothing
        assert ring.late == world.skipped == 0
        # The clock started when frame 0's command was read: frame j >= 1 was captured j periods after.
        assert world.t0 == pytest.approx(100.057, abs=1e-12) and ring.t0 == world.t0
        assert frames[0].capture_wall == pytest.approx(100.0, abs=1e-12)
        for f in frames[1:]:
            assert f.capture_wall == pytest.approx(world.t0 + f.index * 0.01, abs=1e-9)
            assert f.t == pytest.approx(f.index * 0.01, abs=1e-12)  # the simulated times are those of batch
        assert ring.acquisition_s == pytest.approx(0.057, abs=1e-9)
        # Frame 0's command ran for exactly one period before frame 1, as in batch.
        robot = SimulatedRobot(s.pose.initial.cMo)
        robot.send_velocity(v, 0.01)
        assert np.allclose(frames[1].cMo_true, robot.target_pose(), atol=1e-12)
    finally:
        source.close()
        for x in (ring, box):
            x.unlink()
            x.close()


def test_a_controller_that_never_answers_the_acquisition_frame_ends_the_run_with_a_clear_reason(
    default_scenario: Scenario,
) -> None:
    s = _ideal(default_scenario, rate_hz=100.0)
    ring, box = FrameRing.create(4, 0, 0), CommandMailbox.create()
    clock = _Clock()
    source = RingSource(ring, None, lambda: None, 100.0)
    try:
        world = World(s, ring, box, None, acquire_timeout_s=0.5, clock=clock,
                      sleep=lambda dt: setattr(clock, "t", clock.t + dt))
        reason = world.run()  # frame 0 published, then no command: the world does not wait for ever
        assert reason == "no command answered the acquisition frame within 0.5 s"
        assert 100.5 <= clock.t <= 100.5 + 0.002 and ring.published == 1 and ring.ended
        first = source.grab()
        assert first is not None and first.index == 0
        with pytest.raises(SourceFailed, match=r"no command answered the acquisition frame \(frame 0\) within 0.5 s"):
            source.grab()
    finally:
        source.close()
        for x in (ring, box):
            x.unlink()
            x.close()


def _command_at_rate(mailbox_name: str, rate_hz: float, ready: "mp.Queue[int]") -> None:
    """A controller process: the same command at ``rate_hz`` forever (until killed)."""
    box = CommandMailbox.attach(mailbox_name)
    ready.put(os.getpid())
    v = np.array([0.0, 0.0, 0.01, 0.0, 0.0, 0.0])
    while True:
        box.send(v, -1, 1.0 / rate_hz)
        time.sleep(1.0 / rate_hz)


def _wait_for(predicate, timeout_s: float) -> float:  # noqa: ANN001
    t0 = time.perf_counter()
    while not predicate():
        if time.perf_counter() - t0 > timeout_s:
            raise AssertionError(f"not within {timeout_s} s")
        time.sleep(0.001)
    return time.perf_counter() - t0


@pytest.fixture()
def world_and_controller(default_scenario: Scenario):  # noqa: ANN201
    s = _ideal(default_scenario, rate_hz=100.0, watchdog=3)
    world = WorldProcess(s, n_slots=4)
    world.start()
    world.wait_running()
    world.command_signal.post()  # go
    ctx = mp.get_context("spawn")
    ready: mp.Queue[int] = ctx.Queue()
    controller = ctx.Process(target=_command_at_rate, args=(world.mailbox.name, 100.0, ready), daemon=True)
    controller.start()
    ready.get(timeout=60)
    try:
        yield world, controller
    finally:
        if controller.is_alive():
            os.kill(controller.pid, signal.SIGCONT)
            controller.kill()
        controller.join(5)
        world.close()


def test_the_world_stops_the_robot_when_the_controller_is_killed(world_and_controller) -> None:  # noqa: ANN001
    world, controller = world_and_controller
    box = world.mailbox
    _wait_for(lambda: box.state().velocity_now[2] == 0.01, 10.0)
    z0 = box.state().cMo[2, 3]
    os.kill(controller.pid, signal.SIGKILL)
    _wait_for(lambda: box.state().watchdog_engaged, 2.0)
    st = box.state()
    assert st.watchdog_trips == 1 and np.all(st.velocity_now == 0.0)
    assert st.cMo[2, 3] != z0  # it had been moving
    time.sleep(0.1)
    assert np.array_equal(box.state().cMo, st.cMo)  # and now it stands still
    assert world.alive  # the camera keeps running: the world waits for a controller, the robot at rest
    published = world.ring.published
    _wait_for(lambda: world.ring.published > published, 5.0)


def test_the_world_stops_the_robot_while_the_controller_is_stopped_and_resumes_with_it(
    world_and_controller,  # noqa: ANN001
) -> None:
    world, controller = world_and_controller
    box = world.mailbox
    _wait_for(lambda: box.state().velocity_now[2] == 0.01, 10.0)
    os.kill(controller.pid, signal.SIGSTOP)
    _wait_for(lambda: box.state().watchdog_engaged, 2.0)
    assert np.all(box.state().velocity_now == 0.0)
    os.kill(controller.pid, signal.SIGCONT)
    _wait_for(lambda: not box.state().watchdog_engaged, 2.0)  # a fresh command: moving again
    assert box.state().velocity_now[2] == 0.01
    assert box.state().watchdog_trips == 1


def test_the_example_driver_logs_each_fresh_command_holds_a_watchdog_and_ends_on_stop() -> None:
    import subprocess
    import sys

    box = CommandMailbox.create()
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "vsp.robot.logging_driver", box.name, "--rate", "1000", "--watchdog-ms", "50"],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )
        _wait_for(lambda: box.state().heartbeat_wall > 0, 60.0)  # it runs
        for k in range(3):
            box.send(np.array([0.0, 0.0, 0.01 * (k + 1), 0.0, 0.0, 0.0]), k, 0.01)
            _wait_for(lambda k=k: box.state().applied == k + 1, 10.0)
        assert box.state().velocity_now[2] == pytest.approx(0.03)
        _wait_for(lambda: box.state().watchdog_engaged, 5.0)  # no command for 50 ms: zero velocity
        assert np.all(box.state().velocity_now == 0.0)
        box.stop(3)
        out, _ = proc.communicate(timeout=30)
    finally:
        box.unlink()
        box.close()
    assert proc.returncode == 0, out
    lines = [line for line in out.splitlines() if "command" in line or "watchdog" in line]
    assert any("command 1 for frame 0" in line for line in lines)
    assert any("command 3 for frame 2" in line for line in lines)
    assert any("watchdog: no fresh command" in line for line in lines)
    assert any("command 4: stop" in line for line in lines)
    assert "3 commands executed" in out


def test_the_example_driver_says_which_mailbox_it_cannot_find() -> None:
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "vsp.robot.logging_driver", "/vsp-mailbox-none"], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "logging_driver: /vsp-mailbox-none: shared block /vsp-mailbox-none does not exist (its owner ended?)"
    ]


def _start_world_and_die(scenario: Scenario) -> None:
    """A controller killed after its world started and before it unlinked the shared names."""
    world = WorldProcess(scenario, n_slots=4)
    world.start()
    world.wait_running()
    os.kill(os.getpid(), signal.SIGKILL)


def test_a_controller_killed_before_unlinking_leaves_no_shared_name_behind(default_scenario: Scenario) -> None:
    import glob

    ctx = mp.get_context("spawn")
    controller = ctx.Process(target=_start_world_and_die, args=(_ideal(default_scenario),))
    controller.start()
    controller.join(120)
    assert controller.exitcode == -signal.SIGKILL
    pattern = f"/dev/shm/*vsp-*-{controller.pid}-*"
    _wait_for(lambda: not glob.glob(pattern), 10.0)  # the orphaned world removed the ring, mailbox and semaphores

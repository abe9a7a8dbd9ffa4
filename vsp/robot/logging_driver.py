"""An example robot driver on the command mailbox: what a real arm's driver does, with the arm replaced by a log.

A driver for a real arm runs in its own process, attaches to the controller's
:class:`~vsp.ipc.mailbox.CommandMailbox` by name and loops at its own servo rate:

1. read the newest command (:meth:`~vsp.ipc.mailbox.CommandMailbox.command`; ``count`` tells a fresh one);
2. send its velocity (camera frame, m/s and rad/s) to the arm; ``stop`` set: bring the arm to rest and end;
3. hold a watchdog: no fresh command for ``watchdog_s`` (the scenario's ``safety.watchdog_periods`` frame
   periods), command zero velocity until the next fresh one;
4. publish what it executes (:meth:`~vsp.ipc.mailbox.CommandMailbox.publish_state`), so the controller can see it.

This one logs each change instead of moving an arm::

    python -m vsp.robot.logging_driver /vsp-mailbox-1234-abcd --rate 500 --watchdog-ms 12.5

It is the robot half of docs/realtime.md ("A real arm"); the simulated world
(:mod:`vsp.world.simulated_world`) is the other implementation of the same contract.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections.abc import Callable

import numpy as np

from vsp.ipc.mailbox import CommandMailbox

log = logging.getLogger(__name__)


def run_logging_driver(
    mailbox: CommandMailbox,
    rate_hz: float = 500.0,
    watchdog_s: float = 0.1,
    max_seconds: float | None = None,
    say: Callable[[str], None] = log.info,
) -> int:
    """Serve the mailbox until the controller says stop (or ``max_seconds``); returns the commands executed."""
    period = 1.0 / rate_hz
    applied, executed, trips = 0, 0, 0
    velocity = np.zeros(6)
    last_fresh = time.perf_counter()
    stopped_by_watchdog = False
    end = None if max_seconds is None else time.perf_counter() + max_seconds
    while end is None or time.perf_counter() < end:
        now = time.perf_counter()
        cmd = mailbox.command() if mailbox.command_count() != applied else None
        if cmd is not None:
            applied, last_fresh = cmd.count, now
            if cmd.stop:
                say(f"command {cmd.count}: stop (end of the run): arm at rest")
                velocity = np.zeros(6)
                mailbox.publish_state(applied, velocity, trips, False, now)
                break
            executed += 1
            stopped_by_watchdog = False
            velocity = cmd.velocity
            latency_ms = (now - cmd.sent_wall) * 1e3
            say(f"command {cmd.count} for frame {cmd.frame}: v = {np.round(velocity, 5).tolist()} "
                f"({latency_ms:.2f} ms after it was sent)")
        elif not stopped_by_watchdog and applied and now - last_fresh > watchdog_s:
            trips += 1
            stopped_by_watchdog = True
            velocity = np.zeros(6)
            say(f"watchdog: no fresh command for {(now - last_fresh) * 1e3:.1f} ms: zero velocity")
        mailbox.publish_state(applied, velocity, trips, stopped_by_watchdog, now)
        time.sleep(period)
    return executed


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m vsp.robot.logging_driver", description=__doc__.split("\n\n")[0])
    p.add_argument("mailbox", help="the command mailbox's shared-memory name (/vsp-mailbox-...)")
    p.add_argument("--rate", type=float, default=500.0, help="servo rate of the driver (Hz, default 500)")
    p.add_argument("--watchdog-ms", type=float, default=100.0, help="watchdog (ms without a fresh command)")
    p.add_argument("--seconds", type=float, default=None, help="end after this long (default: when told)")
    args = p.parse_args(argv)
    if not args.rate > 0 or not args.watchdog_ms > 0:
        print("logging_driver: --rate and --watchdog-ms must be > 0", file=sys.stderr)
        return 2
    try:
        box = CommandMailbox.attach(args.mailbox)
    except (FileNotFoundError, ValueError) as e:
        print(f"logging_driver: {args.mailbox}: {e}", file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", stream=sys.stdout)
    try:
        n = run_logging_driver(box, args.rate, args.watchdog_ms / 1e3, args.seconds)
    finally:
        box.close()
    log.info("%d commands executed", n)
    return 0


if __name__ == "__main__":
    sys.exit(main())

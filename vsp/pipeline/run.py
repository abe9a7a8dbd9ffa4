"""One run of a scenario on the simulated camera and robot, recorded: :func:`run_scenario` (``vsp run``, the API).

Where the recording is written:

- **batch with a recording** (the default of ``vsp run``; also a given live source, paced by itself): lock-step in
  this process (the simulated world, the tracker, the law), the recorder in its own process
  (:class:`~vsp.pipeline.processes.ProcessServoLoop` without a world process). The camera draws each frame into a
  slot of the recording ring, the recorder reads it there, and building, compressing and writing the messages never
  hold this process's interpreter lock (docs/performance.md, "Fourth round": 15-25 % more frames a second at
  640x480 than the recording thread);
- **an in-process sink** (a callable given as ``sink``, e.g. batch ``vsp run --live``) or **paced in this process**
  (``realtime=True``): the recording thread (:class:`~vsp.pipeline.loop.ServoLoop` with a
  :class:`~vsp.recorder.Recorder`), the sink called with every message;
- no recording: the loop alone.

Both recorders write the same messages (tests/test_processes.py); a batch run is deterministic either way.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from vsp.pipeline.goal import TargetLost
from vsp.pipeline.loop import ServoLoop, SetupError
from vsp.pipeline.memory import check_fits
from vsp.pipeline.processes import ProcessServoLoop
from vsp.pipeline.summary import RunSummary
from vsp.pipeline.tap import chunk_size
from vsp.recorder import Recorder
from vsp.recorder.mcap_recorder import Sink
from vsp.recorder.output import check_output
from vsp.scenario import Scenario, ScenarioError

__all__ = ["run_scenario"]


def run_scenario(
    scenario: Scenario, out: str | Path | None = None, *, realtime: bool = False, sink: Sink | None = None,
    force: bool = False, **loop_options: Any,
) -> RunSummary:
    """Run ``scenario`` on the simulated camera and robot, recording to ``out`` (an MCAP path) when given.

    ``force``: ``out`` may exist (it is replaced at the first frame; a run refused before it leaves it intact).

    ``realtime``: pace the synthetic camera by the wall clock at ``camera.rate_hz`` (default: batch, as fast as
    possible, deterministic). ``sink``: also gets every recorded message (:mod:`vsp.recorder.sink`, e.g. the live
    view). ``loop_options`` go to :class:`~vsp.pipeline.loop.ServoLoop`. The recording is finished (a valid MCAP
    file) whatever ends the run.
    """
    # Everything that can refuse the run (the law built, the goal taught) happens before the output is touched.
    in_processes = out is not None and not realtime and sink is None
    try:
        check_fits(  # a run too large for the machine is refused here, not killed by a signal in the detector
            scenario, supersample=int(loop_options.get("supersample", 4)),
            queue_bytes=int(loop_options.get("queue_bytes", 256 << 20)),
            queue_frames=int(loop_options.get("queue_frames", 256)),
        )
        if not in_processes:
            loop = ServoLoop(scenario, None, realtime=realtime, **loop_options)
    except (TargetLost, ScenarioError):
        raise
    except ValueError as e:
        raise SetupError(str(e)) from e
    if in_processes:
        assert out is not None
        check_output(out, force=force)  # the recorder process's own check, made here: refused before it starts
        # Refusals of the scenario are raised by ProcessServoLoop itself (SetupError, TargetLost), before the
        # recorder process starts.
        return ProcessServoLoop(
            scenario, out, world_process=False, force=force, chunk_size=chunk_size(scenario), **loop_options
        ).run()
    recorder = Recorder(out, chunk_size=chunk_size(scenario), force=force) if out is not None else None
    if recorder is not None and sink is not None:
        recorder.sinks.append(sink)
    loop.recorder = recorder
    try:
        return loop.run()
    except BaseException:
        if recorder is not None:  # failed before the first frame: no file is left (an existing one is untouched)
            recorder.abort()
        raise
    finally:
        if recorder is not None:
            recorder.close()

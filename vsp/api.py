"""The top-level Python API: ``vsp.load_scenario``, ``vsp.run``, ``vsp.load_recording``, ``vsp.replay``.

What the command line does, as functions::

    import vsp

    scenario = vsp.load_scenario("default", gain=1.2, camera={"rate_hz": 60})
    summary = vsp.run(scenario, out="run.mcap")
    print(summary.status, summary.final_error_px, summary.to_json())
    rec = vsp.load_recording("run.mcap")           # rec.uv, rec.velocity, rec.wMc, ...
    result = vsp.replay("run.mcap")                  # result.matches, result.max_diff
    what_if = vsp.replay("run.mcap", law="pbvs")     # what PBVS would have sent on the same frames

The heavy modules (the pipeline, the native module, the MCAP readers) are imported when a function is first
called, so ``import vsp`` stays cheap.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from vsp.analysis.recording import Recording
    from vsp.pipeline.loop import RunSummary, StopRequest
    from vsp.replay.replay import ReplayResult
    from vsp.scenario import Scenario

__all__ = ["load_recording", "load_scenario", "replay", "run"]


def load_scenario(name_or_path: "str | Path | Scenario", **overrides: Any) -> "Scenario":
    """A validated scenario: a built-in name (``"default"``, ``"paper:NAME"``) or a TOML file, with ``overrides``.

    Parameters
    ----------
    name_or_path:
        A scenario file, a built-in name, or a :class:`~vsp.scenario.Scenario` to override.
    **overrides:
        Scenario keys: top level (``gain=1.2``), sections as dicts (``camera={"rate_hz": 60}``, which change only
        the keys given), or dotted through a dict (``**{"errors.intrinsics_factor": [1.1, 0.9, 1, 1]}``).
        Validated here, as the file is (``vsp run --set`` uses the same code).

    Raises
    ------
    FileNotFoundError
        Neither a file nor a built-in name.
    vsp.scenario.ScenarioError
        An invalid file or override; the message names the key and the value.
    """
    from vsp.overrides import override_scenario
    from vsp.scenario import Scenario
    from vsp.scenario import load_scenario as _load
    from vsp.scenarios import resolve

    if isinstance(name_or_path, Scenario):
        return override_scenario(name_or_path, overrides, f"scenario {name_or_path.name!r}")
    path = resolve(str(name_or_path))
    return override_scenario(_load(path), overrides, f"{path} with overrides")


def run(
    scenario: "Scenario | str | Path",
    out: str | Path | None = None,
    realtime: bool = False,
    force: bool = False,
    stop: "StopRequest | None" = None,
    **options: Any,
) -> "RunSummary":
    """Run ``scenario`` on the simulated camera and robot (or ``source=``), recording to ``out`` when given.

    Parameters
    ----------
    scenario:
        A :class:`~vsp.scenario.Scenario`, or a name or file for :func:`load_scenario`.
    out:
        The MCAP file to write (None: no recording).
    realtime:
        Pace the frames by the wall clock at ``camera.rate_hz`` (default: batch, deterministic).
    force:
        Replace an existing file at ``out`` (once the new recording has its first frame; a run refused before
        leaves it as it is); without it an existing file is refused at once and left as it is.
    stop:
        A :class:`vsp.StopRequest`: ``stop.request("why")`` from another thread (or a signal handler) ends the run
        before its next frame, with status ``"interrupted"`` (the recording is finished).
    **options:
        Passed to :class:`~vsp.pipeline.loop.ServoLoop`: ``source=`` (a video, image folder or camera source),
        ``robot=``, ``max_duration_s=``.

    Returns
    -------
    RunSummary
        ``status``, ``final_error_px``, ... (``to_dict()``, ``to_json()``).

    Raises
    ------
    FileExistsError
        ``out`` exists and ``force`` is not given (nothing is written).
    """
    from vsp.pipeline.run import run_scenario
    from vsp.scenario import Scenario

    s = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    out_path = Path(out) if out is not None else None
    if out_path is not None and out_path.exists() and not force:
        raise FileExistsError(f"{out_path}: the file exists (force=True replaces it)")
    return run_scenario(s, out_path, realtime=realtime, stop_request=stop, force=force, **options)


def load_recording(path: str | Path) -> "Recording":
    """A recording as numpy arrays, one row per frame: ``uv``, ``uv_star``, ``velocity``, ``cMo_true``, ``wMc``,
    ``t``, ``frame``, ... (see :class:`vsp.analysis.recording.Recording`); no image is decoded."""
    from vsp.analysis.recording import load_recording as _load

    return _load(path)


#: Options of :func:`replay` that are not scenario overrides.
_REPLAY_OPTIONS = ("out", "tolerance", "goal_image", "prefetch")


def replay(path: str | Path, **options: Any) -> "ReplayResult":
    """Replay a recording through the pipeline again (``vsp replay``), open loop, and compare the commands.

    Parameters
    ----------
    path:
        The recording.
    **options:
        ``out=`` (a new MCAP with the replayed messages), ``tolerance=`` (relative to the run's largest |v|
        component, default 1e-12), ``goal_image=`` (an image array); every other keyword is a what-if change of
        the recorded scenario, as in :func:`load_scenario`: ``law="pbvs"``, ``gain=0.3``,
        ``tracker={"quad_decimate": 2.0}``, ``**{"safety.max_condition_number": 1e4}``.

    Returns
    -------
    ReplayResult
        ``matches``, ``identical``, ``max_diff``, ``first_stop``, ... (``to_dict()``, ``to_json()``).
    """
    from vsp.replay.replay import replay as _replay

    kwargs = {k: options.pop(k) for k in _REPLAY_OPTIONS if k in options}
    return _replay(path, options, **kwargs)

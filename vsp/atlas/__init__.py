"""Convergence atlas: many seeded ideal-feature runs over initial poses, laws and error models (issue 9).

``vsp sweep SWEEP.toml`` (see :mod:`vsp.cli.sweep` and ``docs/atlas.md``). Modules: :mod:`~vsp.atlas.sweep` (the
sweep file), :mod:`~vsp.atlas.sampling` (initial poses), :mod:`~vsp.atlas.outcome` (outcome classes),
:mod:`~vsp.atlas.runner` (the lean ideal-feature runner), :mod:`~vsp.atlas.results` (append-only results and the
summary), :mod:`~vsp.atlas.engines` (local process pool, Ray), :mod:`~vsp.atlas.plots`.
"""

from vsp.atlas.sweep import Sweep, SweepError, load_sweep, loads_sweep, sweep_from_dict

__all__ = ["Sweep", "SweepError", "load_sweep", "loads_sweep", "sweep_from_dict"]

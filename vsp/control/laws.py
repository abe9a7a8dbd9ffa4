"""Imports every law module so that each registers itself with :func:`vsp.control.base.register_law`."""

from vsp.control import (  # noqa: F401
    hybrid,
    hybrid_t,
    ibvs,
    ibvs_lines,
    pbvs,
    planned,  # noqa: F401
)

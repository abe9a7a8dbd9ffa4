"""Imports every law module so that each registers itself with :func:`vsp.control.base.register_law`."""

from vsp.control import hybrid, hybrid_t, ibvs, ibvs_lines, pbvs  # noqa: F401
from vsp.control import planned  # noqa: F401

"""Imports every law module so that each registers itself with :func:`vsp.control.base.register_law`."""

from vsp.control import ibvs  # noqa: F401

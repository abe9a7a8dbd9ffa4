"""``python -m vsp``."""

from vsp.cli import console_main

console_main()

"""Options several subcommands share: ``--set KEY=VALUE`` (scenario overrides)."""

from __future__ import annotations

import argparse
from typing import Any

from vsp.overrides import parse_assignment


def assignment(text: str) -> tuple[str, Any]:
    """argparse type of a ``KEY=VALUE`` option (see :func:`vsp.overrides.parse_assignment`)."""
    try:
        return parse_assignment(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def add_set_option(parser: argparse.ArgumentParser, help: str) -> None:
    """``--set KEY=VALUE`` (repeatable), collected as ``args.settings``: a list of ``(dotted key, value)``."""
    parser.add_argument("--set", type=assignment, action="append", default=[], metavar="KEY=VALUE",
                        dest="settings", help=help)

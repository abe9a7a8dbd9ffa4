"""The ``vsp`` command line: ``main(argv) -> int``, one module per subcommand.

Each subcommand module defines ``register(subparsers)``, which adds its parser and sets ``func(args) -> int``.
Errors a user can fix (bad scenario, unreadable file) print one line naming the problem and exit non-zero; the
traceback is shown only with ``--debug``. ``--debug``, ``-v/--verbose`` and ``-q/--quiet`` are accepted before or
after the subcommand (``vsp --debug run ...``, ``vsp run ... --debug``).
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import traceback
import warnings
from collections.abc import Sequence

from vsp import __version__, _startup
from vsp.cli import bench as _bench
from vsp.cli import check as _check
from vsp.cli import export as _export
from vsp.cli import info as _info
from vsp.cli import recover as _recover
from vsp.cli import replay as _replay
from vsp.cli import reproduce as _reproduce
from vsp.cli import run as _run
from vsp.cli import scenarios as _scenarios
from vsp.cli import sweep as _sweep
from vsp.cli import trajectories as _trajectories

_startup.end_of_startup()  # the command's modules are imported: Ctrl-C is handled by main() from here

# Subcommand modules, in the order ``vsp --help`` lists them.
SUBCOMMANDS = [_run, _sweep, _replay, _trajectories, _bench, _info, _check, _recover, _scenarios, _reproduce, _export]

log = logging.getLogger("vsp")


class UserError(Exception):
    """An error the user can fix; printed as one line."""


def _add_common_options(parser: argparse.ArgumentParser, default: object) -> None:
    """The options every command takes; ``default`` is argparse.SUPPRESS on the subcommands, so that an option
    given before the subcommand is not reset by the subcommand's parser."""
    parser.add_argument("--debug", action="store_true", default=default, help="show tracebacks and debug logging")
    noise = parser.add_mutually_exclusive_group()
    noise.add_argument("-q", "--quiet", action="store_true", default=default,
                       help="no status line or progress bar on the terminal, only errors on stderr")
    noise.add_argument("-v", "--verbose", action="store_true", default=default,
                       help="more: informational log messages, a longer status line")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vsp",
        description="vsp: real-time visual servoing (IBVS, PBVS, 2 1/2 D, planned) on ViSP, recorded to MCAP.",
    )
    parser.add_argument("--version", action="version", version=f"vsp {__version__}")
    _add_common_options(parser, False)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module in SUBCOMMANDS:
        module.register(sub)
    for subparser in sub.choices.values():
        _add_common_options(subparser, argparse.SUPPRESS)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI with ``argv`` (default: ``sys.argv[1:]``); returns the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help, --version or a usage error
        return int(e.code or 0)
    if args.quiet and args.verbose:
        print("vsp: error: -q/--quiet and -v/--verbose exclude each other", file=sys.stderr)
        return 2
    logging.basicConfig(
        level=logging.DEBUG if args.debug else (logging.INFO if args.verbose else
                                                (logging.ERROR if args.quiet else logging.WARNING)),
        format="%(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    try:
        with warnings.catch_warnings():
            if not args.debug:  # numpy's overflow warnings: the run's outcome says what went wrong, in one line
                warnings.simplefilter("ignore", RuntimeWarning)
            return int(args.func(args))
    except KeyboardInterrupt:
        print("vsp: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # stdout closed early (e.g. `vsp scenarios | head`): not an error of vsp's
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # the interpreter's final flush must not raise again
        return 0
    except RecursionError as e:  # input nested too deeply for some parser: still the user's input
        print(f"vsp {args.command}: error: input nested too deeply to read ({e})", file=sys.stderr)
        return 2
    except (UserError, ValueError, FileNotFoundError, OSError, RuntimeError) as e:
        if args.debug:  # the traceback, then the same one line and the same exit status
            traceback.print_exc()
        print(f"vsp {args.command}: error: {e}", file=sys.stderr)
        return 2
    except Exception as e:  # a bug, not the user's input: still one line, the traceback with --debug
        if args.debug:
            traceback.print_exc()
            print(f"vsp {args.command}: internal error: {type(e).__name__}: {e}", file=sys.stderr)
            return 3
        print(f"vsp {args.command}: internal error: {type(e).__name__}: {e} (--debug shows the traceback)",
              file=sys.stderr)
        return 3


def console_main() -> None:
    """Entry point of the ``vsp`` script."""
    sys.exit(main())

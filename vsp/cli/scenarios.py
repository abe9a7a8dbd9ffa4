"""``vsp scenarios [--json] [--show NAME]``: the built-in scenarios, one per line as ``NAME  description``; one of
them (or a file) as a complete TOML template."""

from __future__ import annotations

import argparse
import json
import sys

from vsp.scenario import load_scenario
from vsp.scenario_toml import scenario_toml
from vsp.scenarios import builtin_names, builtin_path, resolve


def description(name: str) -> str:
    """The description of built-in scenario ``name``: its file's leading ``#`` comment lines, up to the first one
    that ends a sentence (a ``.``), joined on one line."""
    path = builtin_path(name)
    if path is None:
        raise FileNotFoundError(f"{name}: no such built-in scenario")
    words: list[str] = []
    for line in path.read_text(encoding="utf-8").splitlines():
        stripped = line.strip()
        if not stripped.startswith("#"):
            break
        words.append(stripped.lstrip("#").strip())
        if words[-1].endswith("."):
            break
    return " ".join(w for w in words if w)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "scenarios",
        help="list the built-in scenarios",
        description="List the built-in scenarios (the default one and the seed papers' experiments, paper:NAME), "
        "one per line with a one-line description. 'vsp run NAME' runs one. --show NAME prints one as a complete "
        "scenario file (every key, with its type and default in a comment) to edit and run with 'vsp run FILE'.",
    )
    what = p.add_mutually_exclusive_group()
    what.add_argument("--json", action="store_true",
                      help="print exactly one JSON array: name, description and file of each built-in scenario")
    what.add_argument("--show", metavar="NAME",
                      help="print the scenario NAME (built-in name or file) as a complete TOML file on stdout")
    p.set_defaults(func=_main)


def _show(name: str) -> str:
    path = resolve(name)
    scenario = load_scenario(path)
    header = (
        f"Scenario {scenario.name!r} ({name}), every key with its value; the comment says what the key accepts "
        "and its default (docs/scenario.md explains each). Edit, then: vsp run THIS_FILE.toml"
    )
    about = _leading_comment(path.read_text(encoding="utf-8"))
    return scenario_toml(scenario, header + (f"\n\n{about}" if about else ""))


def _leading_comment(text: str) -> str:
    """The ``#`` lines a scenario file starts with, joined into one paragraph."""
    words = []
    for line in text.splitlines():
        if not line.strip().startswith("#"):
            break
        words.append(line.strip().lstrip("#").strip())
    return " ".join(w for w in words if w)


def _main(args: argparse.Namespace) -> int:
    if args.show is not None:
        sys.stdout.write(_show(args.show))
        return 0
    names = builtin_names()
    if args.json:
        listing = [{"name": n, "description": description(n), "file": str(builtin_path(n))} for n in names]
        json.dump(listing, sys.stdout)
        sys.stdout.write("\n")
        return 0
    width = max(len(n) for n in names)
    for name in names:
        print(f"{name:<{width}}  {description(name)}")
    return 0

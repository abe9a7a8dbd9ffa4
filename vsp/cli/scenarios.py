"""``vsp scenarios``: the built-in scenarios, one per line as ``NAME  description``."""

from __future__ import annotations

import argparse

from vsp.scenarios import builtin_names, builtin_path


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
        "one per line with a one-line description. 'vsp run NAME' runs one.",
    )
    p.set_defaults(func=_main)


def _main(args: argparse.Namespace) -> int:
    names = builtin_names()
    width = max(len(n) for n in names)
    for name in names:
        print(f"{name:<{width}}  {description(name)}")
    return 0

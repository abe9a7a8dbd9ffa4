"""Scenarios shipped with vsp: ``default`` and the papers' experiments as ``paper:NAME``."""

from __future__ import annotations

from pathlib import Path

_HERE = Path(__file__).resolve().parent


def builtin_path(name: str) -> Path | None:
    """File of the built-in scenario ``name`` (``"default"``, ``"paper:NAME"``), or None."""
    if name.startswith("paper:"):
        path = _HERE / "paper" / f"{name[len('paper:'):]}.toml"
    else:
        path = _HERE / f"{name}.toml"
    return path if path.is_file() else None


def builtin_names() -> list[str]:
    """Names of every built-in scenario."""
    names = sorted(p.stem for p in _HERE.glob("*.toml"))
    names += sorted(f"paper:{p.stem}" for p in (_HERE / "paper").glob("*.toml"))
    return names


def resolve(name_or_path: str) -> Path:
    """A scenario file path: an existing file, else a built-in name."""
    p = Path(name_or_path)
    if p.is_file():
        return p
    if p.is_dir():
        raise IsADirectoryError(f"{name_or_path}: is a directory, not a scenario file")
    builtin = builtin_path(name_or_path)
    if builtin is not None:
        return builtin
    raise FileNotFoundError(
        f"{name_or_path}: no such scenario file or built-in scenario (built-in: {', '.join(builtin_names())})"
    )

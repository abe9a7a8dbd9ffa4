"""The layout version of a recording: ``major.minor`` in the MCAP metadata record ``layout``.

A minor version adds messages or fields (declared in the embedded schemas) and nothing else, so a reader of the
same major version reads a newer file: it takes the keys it knows and ignores the others. A new major version
changes or removes something; a reader refuses it with one line saying why. Recordings made before the layout was
versioned have no ``layout`` record: they are version 1.0.
"""

from __future__ import annotations

#: What this vsp writes. 1.1: every JSON schema declares every key (``additionalProperties: false``); commands
#: say the step's outcome; the replay summary has a schema of its own (``vsp.ReplaySummary``). 1.2: the replay
#: summary's read report says what damage lost (``damages``, ``messages_lost``, ``frames_lost``). 1.3: the run
#: summary has the two parts of the latency (``latency_world_ms``, ``latency_controller_ms``) and the world
#: process's statistics (``world``); a run whose controller died has the summary its recorder wrote
#: (``controller_lost``). 1.4: the run summary says whether a target point went behind the camera
#: (``point_behind_camera``; ``min_border_margin_px`` is then over the frames with every point in front). 1.5: the
#: recorded scenario's tags have an orientation (``target.tags[].tu_deg``; a tag may lie off z = 0). 1.6: the
#: world process's statistics say how many frame times it let pass (``frames_skipped_late``) and where the
#: processes ran (``placement``). 1.7: a paced world's statistics say how long the target's acquisition took
#: (``acquisition_ms``: frame 0 answered before the world's clock started).
LAYOUT_VERSION = "1.7"
#: The metadata record that holds it (``{"version": LAYOUT_VERSION}``).
METADATA_NAME = "layout"
#: The version of a recording without the record.
UNVERSIONED = "1.0"


class LayoutVersionError(ValueError):
    """A recording of another major layout version (the message says which, and which this vsp reads)."""


def layout_metadata() -> dict[str, str]:
    """The metadata record a writer adds to every recording."""
    return {"version": LAYOUT_VERSION}


def _major(version: str) -> int:
    head = version.split(".", 1)[0]
    if not head.isdigit():
        raise LayoutVersionError(f"layout version {version!r} is not of the form major.minor")
    return int(head)


def check_layout(metadata: dict[str, dict[str, str]], source: str) -> str:
    """The layout version of a recording whose metadata records are ``metadata``; ``source`` names it in errors.

    Raises
    ------
    LayoutVersionError
        Another major version, or a version that does not parse.
    """
    version = metadata.get(METADATA_NAME, {}).get("version", UNVERSIONED)
    try:
        major = _major(version)
    except LayoutVersionError as e:
        raise LayoutVersionError(f"{source}: {e}") from None
    if major != _major(LAYOUT_VERSION):
        raise LayoutVersionError(
            f"{source}: recorded with layout version {version}; this vsp reads layout {_major(LAYOUT_VERSION)}.x "
            f"(version {LAYOUT_VERSION})"
        )
    return version

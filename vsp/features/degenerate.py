"""The one exception for "this geometry admits no command" (the loop's ``"singular"`` stop)."""


class DegenerateGeometry(ValueError):
    """The measured points do not determine what a law needs (a pose, a homography, a partial pose, a line, an
    invertible interaction matrix): the per-frame step stops the robot with status ``"singular"``.

    Laws raise it (or return a ``"singular"`` :class:`~vsp.control.base.Command`) for the geometry of a frame; any
    other exception out of a law is an error (bad input the law refuses, or a bug), never a singularity.
    """

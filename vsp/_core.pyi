"""vsp._core: the native core of vsp on ViSP (typed stub).

Conventions shared by every function:

- Images are 2-D ``uint8`` numpy arrays, C-contiguous (``numpy.ascontiguousarray``), at least 1x1; they are read in
  place, never copied (the tracker copies only its small ROI) and never modified. Wrong dtype -> ``TypeError``; wrong
  shape, strides or layout -> ``ValueError``.
- Pixels follow ViSP: ``u`` along columns, ``v`` down rows, pixel centres at *integer* coordinates. The AprilTag
  library reports corners with pixel centres at half-integers; vsp subtracts 0.5 px from its corners (measured on
  rendered frames) so that every corner here is in ViSP's convention.
- Tag corner order ``0..3`` is the AprilTag library's ``p[0..3]``: in the tag frame (x right, y down, z into the tag)
  ``0 = (-s/2, +s/2)``, ``1 = (+s/2, +s/2)``, ``2 = (+s/2, -s/2)``, ``3 = (-s/2, -s/2)`` (see :mod:`vsp.target`).
- Point arrays are real-valued ``(N, k)`` arrays (converted to float64); a non-finite entry, a wrong shape, too few
  points or arrays of different lengths raise ``ValueError``. Poses are 4x4 homogeneous matrices ``cMo``.
- The GIL is released during detection, pose and homography computations.
- Nothing here aborts the process: a numerical failure inside ViSP's linear algebra (e.g. GSL's "SVD decomposition
  failed to converge" on points of magnitude 1e100, which would call ``abort()``) raises ``RuntimeError`` naming it,
  and results that are not what the function promises (a pose whose rotation is not orthonormal, a non-finite
  homography) raise ``RuntimeError`` instead of being returned. Checked by ``tests/test_fuzz_native.py``.
"""

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

__version__: str
#: Version of the ViSP library the module was built against.
visp_version: str

def apriltag_families() -> list[str]:
    """AprilTag families this ViSP build can detect.

    Returns
    -------
    list of str
        E.g. ``["tag16h5", "tag25h7", "tag25h9", "tag36h10", "tag36h11", "tagCircle21h7"]``. ``tagStandard41h12``
        is listed only when ViSP was built with ``VISP_HAVE_APRILTAG_BIG_FAMILY`` (not Debian's ViSP 3.5).
    """

class AprilTagDetector:
    """Full-frame AprilTag detection with ViSP's ``vpDetectorAprilTag``.

    Parameters
    ----------
    family:
        Tag family, one of :func:`apriltag_families` (unknown or unavailable -> ``ValueError``).
    quad_decimate:
        Decimation of the image for quad detection, in [1, 64] (ViSP's ``setAprilTagQuadDecimate``).
    quad_sigma:
        Gaussian blur (pixels) of the decimated image before segmentation, in [0, 100]; ~0.8 makes noisy images
        much faster to segment.
    threads:
        Worker threads, 1..64.
    refine_edges:
        AprilTag's own edge refinement.
    decode_sharpening:
        Sharpening of the decoded bits, in [0, 100].
    refine_corners:
        vsp's sub-pixel refinement on the full-resolution image after detection (see :func:`refine_tag_corners`).
    """

    def __init__(
        self,
        family: str = "tag36h11",
        quad_decimate: float = 1.0,
        quad_sigma: float = 0.0,
        threads: int = 1,
        refine_edges: bool = True,
        decode_sharpening: float = 0.25,
        refine_corners: bool = False,
    ) -> None: ...
    def detect(self, image: NDArray[np.uint8]) -> tuple[NDArray[np.int32], NDArray[np.float64]]:
        """Detect tags in a whole frame.

        Parameters
        ----------
        image:
            (height, width) uint8, C-contiguous.

        Returns
        -------
        ids : (n,) int32
        corners : (n, 4, 2) float64
            Pixels ``(u, v)`` in the documented corner order. Each tag is a strictly convex quadrilateral with its
            corners clockwise on screen, on the frame or beyond it by at most half its longest side (the hidden
            corner of a tag cut by the border); the degenerate quads the AprilTag library decodes on noise
            (self-intersecting, or extrapolated far off the frame) are dropped.

        Raises
        ------
        ValueError
            A frame of more than 32767 pixels on a side (the AprilTag library's limit; it would abort).
        """
    def detect_roi(
        self, image: NDArray[np.uint8], roi: Sequence[int]
    ) -> tuple[NDArray[np.int32], NDArray[np.float64]]:
        """Detect tags inside ``roi = (x, y, width, height)`` only (which must lie in the image).

        The rectangle is copied to an internal buffer; corners are returned in full-image coordinates.
        """
    @property
    def family(self) -> str: ...
    @property
    def quad_decimate(self) -> float: ...
    @property
    def quad_sigma(self) -> float: ...
    @property
    def threads(self) -> int: ...
    @property
    def refine_edges(self) -> bool: ...
    @property
    def decode_sharpening(self) -> float: ...
    @property
    def refine_corners(self) -> bool: ...

class TagTrackerCore:
    """Frame-to-frame tracking: ROI search around the predicted corners, full-frame fallback.

    Prefer :class:`vsp.tracker.TagTracker`, which wraps this class.

    Parameters
    ----------
    family, quad_decimate, quad_sigma, threads, refine_edges, decode_sharpening, refine_corners:
        As :class:`AprilTagDetector`; used for the full-frame search (and the ROI search, unless
        ``roi_quad_decimate`` is set).
    use_roi:
        Search around the previous frame's corners first.
    roi_margin:
        Margin around the predicted corners' bounding box, as a fraction of its larger side, in [0, 10].
    roi_min_margin_px:
        Smallest margin in pixels.
    roi_max_fraction:
        An ROI larger than this fraction of the frame is not worth it: the frame is searched whole, in (0, 1].
    predict_motion:
        Extrapolate each corner with its last image motion (constant velocity) when placing the ROI.
    roi_quad_decimate:
        ``0``: ``quad_decimate``; ``>= 1``: this decimation in the ROI; ``< 0``: automatic, the largest integer up to
        4 keeping the smallest predicted tag side at ``>= -roi_quad_decimate`` decimated pixels.
    redetect_interval:
        When > 0, a full-frame search at least every this many frames.

    Notes
    -----
    The ROI search succeeds when it finds every tag id of the previous frame; otherwise the same frame is searched
    whole. The ROI origin is aligned to ``4 * decimation`` pixels so that AprilTag's threshold tiles coincide with
    a full-frame search's. The tracker resets itself when the frame size changes.
    """

    def __init__(
        self,
        family: str = "tag36h11",
        quad_decimate: float = 1.0,
        quad_sigma: float = 0.0,
        threads: int = 1,
        refine_edges: bool = True,
        decode_sharpening: float = 0.25,
        refine_corners: bool = False,
        use_roi: bool = True,
        roi_margin: float = 0.3,
        roi_min_margin_px: float = 24.0,
        roi_max_fraction: float = 0.6,
        predict_motion: bool = True,
        roi_quad_decimate: float = 0.0,
        redetect_interval: int = 0,
    ) -> None: ...
    def process(self, image: NDArray[np.uint8]) -> tuple[NDArray[np.int32], NDArray[np.float64], str]:
        """Track in the next frame.

        Returns
        -------
        ids : (n,) int32
        corners : (n, 4, 2) float64
            Full-image pixels.
        path : str
            ``"roi"`` when the ROI search answered, ``"full"`` when the whole frame was searched.
        """
    def reset(self) -> None:
        """Forget the previous frames (the next one is searched whole)."""
    @property
    def frames(self) -> int:
        """Frames processed since construction."""
    @property
    def roi_frames(self) -> int:
        """Frames answered by the ROI search."""
    @property
    def fallbacks(self) -> int:
        """ROI searches that missed a tag and fell back to a full-frame search."""
    @property
    def last_roi(self) -> tuple[int, int, int, int] | None:
        """``(x, y, width, height)`` searched first in the last frame, None when it was searched whole at once."""

def refine_tag_corners(
    image: NDArray[np.uint8], corners: ArrayLike, family: str = "tag36h11"
) -> tuple[NDArray[np.float64], bool]:
    """Sub-pixel refinement of one tag's corners on the full-resolution image.

    Each side of the black square is re-measured along its normal at up to 48 places (edge position by the area
    under the normalised intensity profile, which is unbiased for any symmetric blur), fitted with a straight line
    (total least squares, one pass of outlier rejection), and adjacent lines are intersected; twice.

    Parameters
    ----------
    image:
        (height, width) uint8, C-contiguous.
    corners:
        (4, 2) initial corners (pixels), e.g. from :meth:`AprilTagDetector.detect`.
    family:
        Tag family (the black border must be the outermost dark ring: tag36h11, tag36h10, tag25h9, tag25h7,
        tag16h5).

    Returns
    -------
    corners : (4, 2) float64
        Refined corners, or the input when refinement was not possible.
    refined : bool
        False when the tag is too small (black border under ~2 px), touches the image border, lacks contrast, or a
        corner would move by more than 2 px.
    """

def estimate_pose(
    object_points: ArrayLike, image_points: ArrayLike, px: float, py: float, u0: float, v0: float
) -> tuple[NDArray[np.float64], float]:
    """Pose of a known target from n >= 4 correspondences (ViSP's vpPose: Dementhon or Lagrange, then VVS).

    Parameters
    ----------
    object_points:
        (n, 3) points in the target frame (metres).
    image_points:
        (n, 2) pixels.
    px, py, u0, v0:
        Intrinsics (px, py > 0).

    Returns
    -------
    cMo : (4, 4) float64
        A rigid transformation (orthonormal rotation, det +1), finite.
    residual_px : float
        RMS reprojection error in pixels.

    Raises
    ------
    ValueError
        Fewer than 4 points, different lengths, non-finite values, bad intrinsics.
    RuntimeError
        No pose for these correspondences (degenerate points: ViSP fails, or its result is not a rigid motion).
    """

def estimate_pose_hypotheses(
    object_points: ArrayLike, image_points: ArrayLike, px: float, py: float, u0: float, v0: float
) -> list[tuple[NDArray[np.float64], float]]:
    """Both poses of a planar target (the two minima behind the planar pose ambiguity), best first.

    Each hypothesis is initialised in closed form (infinitesimal plane-based pose, Collins and Bartoli 2014) and
    refined by ViSP's virtual visual servoing.

    Parameters
    ----------
    object_points:
        (n, 3) coplanar points in the target frame, n >= 4, not collinear (not coplanar -> ``ValueError``).
    image_points:
        (n, 2) pixels.
    px, py, u0, v0:
        Intrinsics.

    Returns
    -------
    list of (cMo, residual_px)
        Two hypotheses sorted by RMS reprojection error (pixels). A ratio of residuals near 1 means the pose is
        ambiguous from these corners alone.
    """

def pseudo_inverses(L: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Moore-Penrose pseudo-inverses of N matrices in one call (the rule: :func:`vsp.control.task.pinv_batch`).

    Each matrix on its own (its result does not depend on the batch), without the GIL: a full-rank matrix with a
    condition number up to 1e3 through the eigen-decomposition of ``L^T L``, every other through Eigen's Jacobi SVD
    (singular values at most ``max(rows, cols) eps s_max`` dropped). float64 C-contiguous arrays are read in place;
    other integer or float arrays are converted first (any other dtype -> ``TypeError``).

    Parameters
    ----------
    L:
        (N, rows, cols) matrices (another number of dimensions -> ``ValueError``).

    Returns
    -------
    P : (N, cols, rows) float64
        The pseudo-inverses; all nan for a matrix with a non-finite entry.
    cond : (N,) float64
        ``s_max / s_min``; inf where ``s_min`` is 0 or the matrix is not finite.
    """


def warp_texture_nearest(
    dst: NDArray[np.uint8], origin: tuple[int, int], texture: NDArray[np.uint8], texel_from_pixel: ArrayLike
) -> None:
    """Draw ``texture``'s cells into ``dst`` through a homography, nearest cell, in place and without the GIL (the
    synthetic camera's tags, :mod:`vsp.source.synthetic`).

    Each pixel is decided by its absolute coordinates alone, so drawing a region of an image gives the pixels of the
    same region of the whole image drawn, bit for bit. The rule (float64, these operations in this order, no fused
    multiply-add; ``native/render.hpp``): for the pixel ``(x, y)`` and ``H = texel_from_pixel``,
    ``w = H[2,0] x + (H[2,1] y + H[2,2])``; for ``c = k - 0.5`` (``k = 0..cols``) the test
    ``(H[0,0] - c H[2,0]) x + ((H[0,1] - c H[2,1]) y + (H[0,2] - c H[2,2])) >= 0`` (that is ``u >= c``), ``cu``
    the number passed; the same with row 1 of ``H`` for ``v`` (``k = 0..rows``), ``cv``. Where ``w > 0``,
    ``1 <= cu <= cols`` and ``1 <= cv <= rows``, the pixel becomes ``texture[cv - 1, cu - 1]``; every other pixel is
    left as it is. A cell's centre is at integer texel coordinates, its edges at half-integers. Along a row each test
    is monotone in ``x``, so rows are drawn as spans of the same pixels.

    Parameters
    ----------
    dst:
        (height, width) uint8, C-contiguous, writable (read-only -> ``ValueError``; another dtype -> ``TypeError``);
        its pixel ``[i, j]`` is the absolute pixel ``(origin[0] + j, origin[1] + i)``.
    origin:
        Two integers: the absolute coordinates of ``dst[0, 0]`` (beyond 1e9 -> ``ValueError``).
    texture:
        (rows, cols) uint8, C-contiguous: the cells.
    texel_from_pixel:
        (3, 3) finite, entries at most 1e100 in size (so that the tests stay finite; beyond -> ``ValueError``):
        absolute pixel ``(x, y, 1)`` -> texel ``(u, v, w)`` (``w > 0`` on the side that is drawn).
    """


def render_supersampled(
    dst: NDArray[np.uint8], origin: tuple[int, int], supersample: int, background: int,
    layers: Sequence[tuple[str, ArrayLike, ArrayLike | int]],
) -> None:
    """Draw layers over a background at ``supersample`` samples a pixel and axis and write the mean of each pixel's
    samples into ``dst``, in place and without the GIL (the synthetic camera's frames, :mod:`vsp.source.synthetic`).

    The same pixels as: a buffer of ``supersample`` times ``dst``'s size, its first sample the absolute sample
    ``(supersample * origin[0], supersample * origin[1])``, filled with ``background``; each layer drawn into it in
    order, ``("fill", vertices, value)`` by :func:`fill_convex_polygon`'s rule, ``("warp", texture,
    texel_from_pixel)`` by :func:`warp_texture_nearest`'s (both in sample coordinates); then the buffer resized by
    ``1 / supersample`` with OpenCV's ``INTER_AREA`` (for a whole factor: the mean of the samples, a factor of 2
    rounding halves up, any other rounding ``sum * (1 / k^2)`` in float to the nearest). It works a row of samples at
    a time, without the buffer.

    Parameters
    ----------
    dst:
        (height, width) uint8, writable, the pixels of a row adjacent (a C-contiguous array or a view of one:
        ``frame[y0:y1, x0:x1]``); its pixel ``[i, j]`` is the absolute pixel ``(origin[0] + j, origin[1] + i)``.
    origin:
        Two integers.
    supersample:
        1..64.
    background:
        0..255.
    layers:
        Tuples ``("fill", (n, 2) vertices, value)`` or ``("warp", (rows, cols) uint8 texture, (3, 3)
        texel_from_pixel)``; anything else -> ``TypeError`` / ``ValueError`` naming ``layers[i]``.
    """


def fill_convex_polygon(
    dst: NDArray[np.uint8], origin: tuple[int, int], vertices: ArrayLike, value: int
) -> None:
    """Fill a convex polygon into ``dst`` with ``value``, in place and without the GIL (the synthetic camera's white
    boards, :mod:`vsp.source.synthetic`).

    Each pixel is decided by its absolute coordinates alone (a region drawn alone equals the same region of the whole
    image drawn, bit for bit): the pixel ``(x, y)`` is filled when its centre is inside the polygon or on an edge.
    The rule (float64, these operations in this order, no fused multiply-add; ``native/render.hpp``): for each edge
    ``p -> q``, ``A = p.y - q.y``, ``B = q.x - p.x``, ``C = p.x q.y - q.x p.y`` and ``e = A x + (B y + C)``; ``s`` the
    sign of the sum of the ``C`` (twice the signed area); filled when ``s e >= 0`` for every edge. No area: nothing.

    Parameters
    ----------
    dst:
        (height, width) uint8, C-contiguous, writable; its pixel ``[i, j]`` is the absolute pixel
        ``(origin[0] + j, origin[1] + i)``.
    origin:
        Two integers: the absolute coordinates of ``dst[0, 0]``.
    vertices:
        (n, 2) finite, entries at most 1e100 in size, n >= 3: the corners in order, either way round; convex.
    value:
        0..255.
    """


def planar_poses(
    points_o: NDArray[np.float64], xy: NDArray[np.float64], step_tol: float, max_iterations: int
) -> tuple[NDArray[np.float64], NDArray[np.int32]]:
    """Poses of a planar target for N runs in one call (the method: :mod:`vsp.features.planar_pose`).

    Each run is computed on its own (its result does not depend on the batch), without the GIL. float64
    C-contiguous arrays are read in place; other integer or float arrays are converted first (any other dtype ->
    ``TypeError``). Unlike the other functions here, non-finite points are not an error: their run fails (status 2).

    Parameters
    ----------
    points_o:
        (m, 3) model points in the target frame, z = 0.
    xy:
        (N, m, 2) their normalized image coordinates in each run (a wrong shape -> ``ValueError``).
    step_tol, max_iterations:
        A run's Gauss-Newton stops after a step below ``step_tol`` (max of |v|, m and rad), or after
        ``max_iterations`` steps (negative values -> ``ValueError``).

    Returns
    -------
    cMo : (N, 4, 4) float64
        The pose of each run; all nan where it failed.
    status : (N,) int32
        0: a pose; 1: fewer than 4 points; 2: the points do not determine a pose in front of the camera (collinear,
        behind it, a singular system, or not finite).
    """

def estimate_homography(
    p_star: ArrayLike,
    p: ArrayLike,
    method: str = "dlt",
    threshold: float = 2.0,
    max_iterations: int = 2000,
    confidence: float = 0.999,
    seed: int = 0,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Homography ``p ~ G p*`` from n >= 4 correspondences.

    Parameters
    ----------
    p_star, p:
        (n, 2) points in the reference (desired) and current images, any unit (pixels or normalized).
    method:
        ``"dlt"``: normalised DLT (Hartley) on all points; ``"ransac"``: RANSAC on 4-point samples (samples with
        three collinear points skipped, adaptive number of iterations), then normalised DLT on the consensus set.
    threshold:
        RANSAC inlier threshold on the transfer error ``|p - G p*|``, in the unit of the points.
    max_iterations, confidence:
        RANSAC stopping rules.
    seed:
        Seed of RANSAC's sampling.

    Returns
    -------
    G : (3, 3) float64
        Unit Frobenius norm, ``G[2, 2] >= 0``.
    inliers : (n,) bool
        All True for ``"dlt"``.

    Raises
    ------
    ValueError
        Fewer than 4 points, different lengths, non-finite values, coincident or collinear points, or a
        configuration that does not determine G (e.g. three of four points collinear).
    RuntimeError
        RANSAC found no consensus set of 4 points.
    """

def homography_transfer_errors(G: ArrayLike, p_star: ArrayLike, p: ArrayLike) -> NDArray[np.float64]:
    """Transfer errors ``|p - G p*|`` (n,), in the unit of the points (inf for points mapped to infinity)."""

def run_homographies(
    p_star: ArrayLike,
    p: ArrayLike,
    px: float,
    py: float,
    u0: float,
    v0: float,
    reference_normals: ArrayLike,
) -> tuple[
    NDArray[np.bool_], list[str], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
    NDArray[np.int32], NDArray[np.bool_],
]:
    """The homographies of N runs between their desired and current pixels, each decomposed with its reference normal.

    For each run: ``p ~ G p_star`` by normalised DLT (as ``estimate_homography``), ``H = A^-1 G A`` with the
    intrinsics A, then ``decompose_homography(H, x_star, x, reference_normals[j])`` on the normalized coordinates,
    without the GIL. A run whose estimate or decomposition fails is reported, the others are kept.

    Parameters
    ----------
    p_star:
        (m, 2) desired pixels, m >= 4, shared by the runs.
    p:
        (N, m, 2) current pixels of each run.
    px, py, u0, v0:
        The intrinsics.
    reference_normals:
        (N, 3) each run's expected n* (need not be unit); a row whose first entry is NaN: the optical axis.

    Returns
    -------
    ok : (N,) bool
        The run has a decomposition.
    errors : list of str
        Why a run has none ('' where it has).
    H : (N, 3, 3) float64
        Each Euclidean homography scaled as ``decompose_homography`` returns it (identity where not ok).
    R, t_over_d, n_star : (N, 3, 3), (N, 3), (N, 3) float64
        The best solution of each run (identity, 0 and the z axis where not ok).
    violations : (N,) int32
        Correspondences the best solution puts behind a camera.
    pure_rotation : (N,) bool
        H is a rotation (n* not observable).
    """

def decompose_homography(
    H: ArrayLike, x_star: ArrayLike, x: ArrayLike, reference_normal: ArrayLike | None = None
) -> tuple[NDArray[np.float64], list[tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], int]], bool]:
    """Solutions of ``H = R + (t/d*) n*^T`` for a Euclidean homography ``x ~ H x*`` (normalized coordinates).

    The SVD-based analytical decomposition (Faugeras; Ma, Soatto, Kosecka and Sastry, sec. 5.3) gives four
    solutions, two of which put the points in front of both cameras in general.

    Parameters
    ----------
    H:
        (3, 3) Euclidean homography, any scale and sign (``H = A^-1 G A`` for a pixel homography G).
    x_star, x:
        (n, 2) normalized coordinates of correspondences in the desired and current images, n >= 1 (sign of H and
        visibility test).
    reference_normal:
        (3,) expected n* (need not be unit); default: the optical axis ``(0, 0, 1)`` of c*.

    Returns
    -------
    H : (3, 3) float64
        The input scaled so that its middle singular value is 1 and ``(H x*)_z > 0``. Then ``det(H) = d/d*``.
    solutions : list of (R, t_over_d, n_star, violations)
        ``R = cRc*``, ``t_over_d = c t c* / d*``, ``n_star`` unit normal in c* pointing to the plane, and the number
        of correspondences the solution puts behind a camera. Sorted best first: fewest violations, then ``n_star``
        closest to the reference normal.
    pure_rotation : bool
        H is a rotation (t = 0): one solution, whose n_star is the reference normal (not observable).

    Raises
    ------
    ValueError
        Non-finite or singular H, bad point arrays, zero reference normal.
    """

"""Claim 14 (seed 003, Section 2.3, eq. (6)-(10)): the rotation angle and r from the homography under calibration
errors.

Seed 003: with the controller's intrinsics A^ instead of A, the measured normalized points are p^ = dA p with
dA = A^-1 A (eq. (6)), so the estimated homography is H^ = dA H dA^-1 (eq. (7)). Writing
H^ = dA R dA^-1 + (dA t / d\\*)(n\\*^T dA^-1), the first term is similar to R: same eigenvalues, so the same rotation
angle theta, and eigenvector dA u for the eigenvalue 1 (eq. (9): theta^ = theta, u^ = dA u / |dA u|); and
r^ = det(H^) = det(H) = r (eq. (10)). vsp's own claim 4 gives 111.0 deg (coarse) and 117.6 deg (bad) for a true
105.7 deg, which contradicts eq. (9).

**What is checked, on the initial images of ``paper:hybrid-calibration-exact``, ``-coarse`` and ``-bad``** (the pixels
the controller measures at the first frame, decomposed by :class:`vsp.features.homography.HomographyDecomposition`
as the 2 1/2 D law does, with the controller's intrinsics):

1. *Defects first.* (a) vsp's estimated H^ (normalized: middle singular value 1) equals dA H dA^-1 up to scale
   (eq. (7) holds in vsp's estimation); (b) every solution (R^, t^/d\\*, n^\\*) reproduces its input exactly,
   R^ + (t^/d\\*) n^\\*^T = H^ (the decomposition is exact, R^ a rotation); (c) with the true intrinsics R^ = R.
2. *Eq. (9)-(10) as stated.* The first term M = dA R dA^-1 has trace(M) = trace(R), hence angle theta, and axis
   dA u; det(dA H dA^-1) = det(H).
3. *What a decomposition returns.* The split of H^ into "similar to a rotation" plus rank 1 is not unique, and nothing
   in H^ tells which one is dA R dA^-1 (that needs the homography of the plane at infinity, R itself). Every
   decomposition algorithm (Faugeras-Lustman, seed 003's [5], as vsp's) returns the split whose first term is a
   rotation, R^ + t^ n^T; since M is not orthogonal (|M^T M - I| below) R^ != M and its angle differs. And the
   normalization that makes det(H) = r (middle singular value 1) rescales H^ by sigma_2(dA H dA^-1) != 1, so
   r^ = det(H^) / sigma_2^3 != r. The same holds with t = 0 (pure rotation: H^ = M exactly, up to scale): there the
   angle of H^'s own eigenvalues is theta, the decomposition's is not.

Scenarios: ``paper:hybrid-calibration-exact``, ``paper:hybrid-calibration-coarse``, ``paper:hybrid-calibration-bad``
(their initial images).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from vsp.features.homography import HomographyDecomposition
from vsp.features.points import project_points
from vsp.geometry import inverse, rotation_angle_deg, thetau_from_rotation
from vsp.reproduce.issue21 import SUMMARY_SECTION, add_verdict
from vsp.reproduce.result import ClaimResult
from vsp.reproduce.runs import paper_scenario, record_run
from vsp.scenario import Scenario

Array = NDArray[np.float64]

__all__ = ["SUMMARY_SECTION", "analyse", "reproduce"]

SEEDS = "[003]"
CLAIM = (
    "Eq. (9)-(10): under camera calibration errors the rotation angle computed from the homography is the true one "
    "(the axis is dA u), and r = d/d* is computed without error."
)
NUMBER = 14
SLUG = "homography-invariance"
TITLE = "Malis eq. (9)-(10): the homography's rotation angle under calibration errors"
CALIBRATIONS = ("exact", "coarse", "bad")


def normalized(H: Array) -> Array:
    """``H`` scaled so that its middle singular value is 1, with a positive determinant."""
    s = np.linalg.svd(H, compute_uv=False)
    Hn = H / s[1]
    return Hn if np.linalg.det(Hn) > 0 else -Hn


def angle_between_deg(a: Array, b: Array) -> float:
    """Angle between two directions (deg), sign ignored."""
    c = abs(float(a @ b)) / (float(np.linalg.norm(a)) * float(np.linalg.norm(b)))
    return math.degrees(math.acos(min(1.0, c)))


def trace_angle_deg(M: Array) -> float:
    """The rotation angle of the eigenvalues {1, e^{+-i theta}} of a matrix similar to a rotation, from its trace."""
    return math.degrees(math.acos(float(np.clip((np.trace(M) - 1.0) / 2.0, -1.0, 1.0))))


def unit_eigenvector(M: Array) -> Array:
    """The real eigenvector of ``M`` for its eigenvalue closest to 1, unit length."""
    w, V = np.linalg.eig(M)
    k = int(np.argmin(np.abs(w - 1.0)))
    v = np.real(V[:, k])
    return v / np.linalg.norm(v)


@dataclass(frozen=True)
class Analysis:
    """The homography of one calibration at the initial image (angles in degrees)."""

    name: str
    factor: tuple[float, ...]
    true_angle: float
    estimated_angles: tuple[float, ...]
    selected_thetau: Array
    eq7_residual: float
    decomposition_residual: float
    M_angle: float
    M_orthogonality: float
    axis_vs_dA_u: float
    axis_vs_u: float
    M_axis_vs_dA_u: float
    r_true: float
    r_estimated: float
    det_similarity: float
    eigen_angle: float


def analyse(name: str, scenario: Scenario, p_star: Array, p: Array, t_zero: bool = False) -> Analysis:
    """Decompose the homography between ``p_star`` (desired) and ``p`` (current) pixels with the controller's
    intrinsics, against the true geometry of ``scenario`` (``t_zero``: the current camera is the desired one
    rotated about its centre)."""
    true_A = scenario.camera.intrinsics
    ctrl = true_A.scaled(scenario.errors.intrinsics_factor)
    dA = np.linalg.solve(ctrl.matrix, true_A.matrix)
    cdMo, cMo = scenario.pose.desired.cMo, scenario.pose.initial.cMo
    cMcd = cMo @ inverse(cdMo)
    if t_zero:
        cMcd = cMcd.copy()
        cMcd[:3, 3] = 0.0
    R, t = cMcd[:3, :3], cMcd[:3, 3]
    n_star = cdMo[:3, 2]
    d_star = float(n_star @ cdMo[:3, 3])
    H = R + np.outer(t, n_star) / d_star
    dec = HomographyDecomposition.from_pixels(p_star, p, ctrl)
    Hhat = dec.H
    sim = dA @ H @ np.linalg.inv(dA)
    eq7 = float(np.linalg.norm(Hhat - normalized(sim)) / np.linalg.norm(Hhat))
    dec_res = max(float(np.linalg.norm(s.R + np.outer(s.t_over_d, s.n_star) - Hhat)) for s in dec.solutions)
    M = dA @ R @ np.linalg.inv(dA)
    u = thetau_from_rotation(R)
    u = u / np.linalg.norm(u)
    dA_u = dA @ u
    est_u = thetau_from_rotation(dec.R)
    return Analysis(
        name,
        tuple(scenario.errors.intrinsics_factor),
        rotation_angle_deg(R),
        tuple(rotation_angle_deg(s.R) for s in dec.solutions),
        np.degrees(thetau_from_rotation(dec.R)),
        eq7,
        dec_res / float(np.linalg.norm(Hhat)),
        trace_angle_deg(M),
        float(np.linalg.norm(M.T @ M - np.eye(3))),
        angle_between_deg(est_u, dA_u),
        angle_between_deg(est_u, u),
        angle_between_deg(unit_eigenvector(M), dA_u),
        float(np.linalg.det(normalized(H))),
        dec.r,
        float(np.linalg.det(sim) / np.linalg.det(H)),
        math.degrees(float(np.abs(np.angle(np.linalg.eigvals(Hhat))).max())),
    )


def _pixels(scenario: Scenario, mode: str, t_zero: bool) -> tuple[Array, Array]:
    """(p_star, p): the desired and the initial pixels of the target's points as the controller gets them."""
    if mode == "rendered" and not t_zero:
        rec = record_run(scenario.replace(max_iterations=1)).rec
        return np.asarray(rec.uv_star[0], dtype=float), np.asarray(rec.uv[0], dtype=float)
    A = scenario.camera.intrinsics
    pts = scenario.target.model.points
    cdMo = scenario.pose.desired.cMo
    cMo = scenario.pose.initial.cMo
    if t_zero:
        cMcd = cMo @ inverse(cdMo)
        cMcd[:3, 3] = 0.0
        cMo = cMcd @ cdMo
    xy_star, _ = project_points(cdMo, pts)
    xy, Z = project_points(cMo, pts)
    if np.any(Z <= 0.0):
        raise ValueError(f"{scenario.name}: a target point is behind the rotated camera")
    return A.to_pixels(xy_star), A.to_pixels(xy)


def reproduce(mode: str = "ideal", figures: Path | None = None, quick: bool = False) -> ClaimResult:
    """Analyse the initial homography of the three calibrations (``quick`` changes nothing: no runs but the
    rendered first frames)."""
    res = ClaimResult(NUMBER, SLUG, TITLE, mode, [f"paper:hybrid-calibration-{c}" for c in CALIBRATIONS])
    out: dict[str, Analysis] = {}
    for c in CALIBRATIONS:
        s = paper_scenario(f"hybrid-calibration-{c}", mode)
        out[c] = analyse(c, s, *_pixels(s, mode, False))
        if c != "exact":
            out[f"{c}, t = 0"] = analyse(f"{c}, t = 0", s, *_pixels(s, mode, True), t_zero=True)
    res.data["analyses"] = out
    exact = out["exact"]
    res.add(
        "true_angle",
        "true rotation angle between the initial and the desired camera",
        exact.true_angle,
        "deg",
        "105.7 (|theta-u| of Table 1's exact row)",
        digits=4,
    )
    paper = {"coarse": "106.9 (Table 1)", "bad": "106.0 (Table 1)", "exact": "105.7"}
    for key, a in out.items():
        res.add(
            f"{key}_angle",
            f"{key}: angle of the decomposition's R^ (selected; other solution)",
            ", ".join(f"{x:.4g}" for x in a.estimated_angles[:2]) + " deg",
            paper.get(key, "theta (eq. 9)"),
        )
        res.add(
            f"{key}_M_angle", f"{key}: angle of dA R dA^-1 from its trace (eq. 9)", a.M_angle, "deg", "theta", digits=4
        )
        res.add(
            f"{key}_eigen_angle",
            f"{key}: argument of H^'s complex eigenvalues",
            a.eigen_angle,
            "deg",
            "theta when t = 0",
            digits=4,
        )
        res.add(
            f"{key}_axis",
            f"{key}: axis of R^ against dA u (eq. 9) / against the true u",
            f"{a.axis_vs_dA_u:.3g} / {a.axis_vs_u:.3g} deg",
            "0 / -",
        )
        res.add(
            f"{key}_r",
            f"{key}: r^ = det(H^) against the true r = d/d*",
            f"{a.r_estimated:.4g} / {a.r_true:.4g}",
            paper="equal (eq. 10)",
        )
        res.add(f"{key}_eq7", f"{key}: |H^ - dA H dA^-1| / |H^| (both normalized; eq. 7)", a.eq7_residual, "", "0")
        res.add(
            f"{key}_decomposition",
            f"{key}: largest |R^ + t^ n^T - H^| / |H^| over the solutions",
            a.decomposition_residual,
            "",
            "0",
        )
        res.add(
            f"{key}_orthogonality", f"{key}: |M^T M - I| for M = dA R dA^-1", a.M_orthogonality, "", "0 for a rotation"
        )
    wrong = [out[k] for k in out if k != "exact"]
    res.check(
        "no defect: vsp's estimated H^ is dA H dA^-1 (eq. 7) to 1e-9, for every calibration",
        all(a.eq7_residual < 1e-9 for a in out.values())
        or mode == "rendered"
        and all(a.eq7_residual < 1e-2 for a in out.values()),
        ", ".join(f"{a.name}: {a.eq7_residual:.1e}" for a in out.values()),
    )
    res.check(
        "no defect: every solution of the decomposition reproduces H^ exactly (R^ a rotation)",
        all(a.decomposition_residual < 1e-9 for a in out.values()),
        f"worst {max(a.decomposition_residual for a in out.values()):.1e}",
    )
    angle_tol = 0.01 if mode == "ideal" else 0.1  # rendered: the detector's corner noise
    res.check(
        f"no defect: with the true intrinsics the decomposition's angle is the true one ({angle_tol:g} deg)",
        abs(exact.estimated_angles[0] - exact.true_angle) < angle_tol,
        f"{exact.estimated_angles[0]:.5g} vs {exact.true_angle:.5g}",
    )
    res.check(
        "eq. (9) as algebra: dA R dA^-1 has the true angle and the axis dA u",
        all(abs(a.M_angle - a.true_angle) < 1e-6 and a.M_axis_vs_dA_u < 1e-6 for a in out.values()),
        "",
    )
    res.check(
        "eq. (10) as algebra: det(dA H dA^-1) = det(H)", all(abs(a.det_similarity - 1) < 1e-9 for a in out.values())
    )
    pure = [out[k] for k in out if k.endswith("t = 0")]
    res.check(
        "with t = 0, H^'s own eigenvalues give the true angle (H^ = dA R dA^-1 up to scale)",
        all(abs(a.eigen_angle - a.true_angle) < 1e-6 for a in pure),
        ", ".join(f"{a.name}: {a.eigen_angle:.6g}" for a in pure),
    )
    res.check(
        "eq. (9) for the decomposition: the angle of R^ is the true one within 2 deg under coarse and bad "
        "calibration (the seed's claim)",
        all(abs(a.estimated_angles[0] - a.true_angle) < 2.0 for a in wrong),
        ", ".join(f"{a.name}: {a.estimated_angles[0]:.4g}" for a in wrong),
    )
    res.check(
        "eq. (10) for the decomposition: r^ = r within 1 %",
        all(abs(a.r_estimated / a.r_true - 1) < 0.01 for a in wrong),
        ", ".join(f"{a.name}: {a.r_estimated:.4g} vs {a.r_true:.4g}" for a in wrong),
    )
    co, bad = out["coarse"], out["bad"]
    angle_ok = all(abs(a.estimated_angles[0] - a.true_angle) < 2.0 for a in wrong)
    r_ok = all(abs(a.r_estimated / a.r_true - 1) < 0.01 for a in wrong)
    add_verdict(
        res,
        f"eq. (9): the rotation angle from the homography does not depend on calibration errors "
        f"(Table 1: 106.9 / 106.0 deg for {co.true_angle:.4g})",
        f"decomposition: {co.estimated_angles[0]:.4g} deg coarse, {bad.estimated_angles[0]:.4g} deg bad "
        f"(t = 0: {out['coarse, t = 0'].estimated_angles[0]:.4g} / {out['bad, t = 0'].estimated_angles[0]:.4g}); "
        f"dA R dA^-1 itself has {co.M_angle:.4g} deg but is no rotation and not observable",
        "within 2 deg of the true angle; no defect in the estimation (eq. 7 to 1e-15) or decomposition",
        "reproduced" if angle_ok else "contradicts",
    )
    add_verdict(
        res,
        "eq. (10): r = d/d* = det(H) is computed without error",
        f"r^ {co.r_estimated:.4g} coarse, {bad.r_estimated:.4g} bad, for r = {co.r_true:.4g}",
        "within 1 %; det(dA H dA^-1) = det(H) holds, the normalization sigma_2 = 1 breaks it",
        "reproduced" if r_ok else "contradicts",
    )
    if mode == "ideal":
        res.notes.append(
            "No defect in vsp's estimation or decomposition: H^ is dA H dA^-1 to "
            f"{max(a.eq7_residual for a in out.values()):.0e} and every solution reproduces H^ to "
            f"{max(a.decomposition_residual for a in out.values()):.0e}. Eq. (9) "
            f"holds for the matrix dA R dA^-1 (its trace gives {co.M_angle:.4g} deg), but no algorithm can take that "
            f"matrix out of H^: the decomposition returns the split of H^ whose first term is a rotation, and "
            f"dA R dA^-1 is not one (|M^T M - I| = {co.M_orthogonality:.2g} coarse, {bad.M_orthogonality:.2g} bad). "
            "The "
            f"rotation found is {co.estimated_angles[0]:.4g} deg (coarse) and {bad.estimated_angles[0]:.4g} deg (bad) "
            f"for a true {co.true_angle:.4g} deg; even for a pure rotation (t = 0, where H^ is dA R dA^-1 up to scale) "
            f"the decomposition gives {out['coarse, t = 0'].estimated_angles[0]:.4g} / "
            f"{out['bad, t = 0'].estimated_angles[0]:.4g} deg: H^ is then not a rotation, so the decomposition splits "
            "it into a rotation plus a non-zero t^ n^T (the angle of H^'s own complex eigenvalues, available only when "
            "t = 0 is known, is the true one). Eq. (10) fails because det(H) = r needs H scaled to a middle singular "
            "value of 1, and dA H dA^-1 has another one: "
            f"r^ = {co.r_estimated:.4g} (coarse), {bad.r_estimated:.4g} (bad) for r = {co.r_true:.4g}. The seed's "
            "Table 1 has 106.9 and 106.0 deg; the extracted text gives no numbers for its coarse and bad "
            "calibrations (vsp's factors are its own), so that closeness cannot be recomputed here."
        )
    if mode != "ideal":
        res.notes.append(
            "The three calibrations use the corners the detector finds in the rendered initial and desired frames; "
            "the t = 0 rows have no rendered scene (the camera rotated about its centre) and use projected corners.")
    return res

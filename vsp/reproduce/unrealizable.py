"""Claim 12 (seeds 001 Section 2.2 and 000 Section 2.2): the local minimum of IBVS is an unrealizable image motion.

Seed 001: with 4 points the interaction matrix L (8 x 6, rank 6) has a kernel of L^T of dimension 2; the law
v = -lambda L^+ e stops wherever the error e = s - s\\* lies in Ker L^T, and such an e is an image motion no camera
motion can produce: the first-order change of |e|^2 under a camera screw delta is 2 e^T L delta = 0 for every delta.

**Measured at vsp's local minimum** (``paper:local-minimum-ibvs-current``, claim 2), at the camera pose where the run
ends and at the exact equilibrium (the run's end refined by Gauss-Newton on L^T e = 0 over the camera twist), with
the true depths and intrinsics:

- rank L and dim Ker L^T = 8 - rank L (singular values of L);
- the part of e in the range of L: |L L^+ e| / |e| (0 at an equilibrium), and the cosine between L^T e and the
  columns of L, |L^T e| / (|L| |e|);
- *no camera motion reduces the error*: |e|^2 after every camera screw of a sample (the 12 screws +-h along each
  axis and 500 seeded random directions, each at h = 10^-4, 10^-3 and 10^-2; translation in m, rotation in rad,
  the screw applied as the simulated robot applies it), against |e|^2 at the equilibrium; and the Hessian of
  1/2 |e|^2 over the screw by central differences, whose eigenvalues must all be positive for a strict local minimum.

Scenarios: ``paper:local-minimum-ibvs-current``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from vsp.features.points import point_interaction_matrix, project_points
from vsp.geometry import exp_se3, inverse, pose_error
from vsp.reproduce.issue21 import SUMMARY_SECTION, add_verdict
from vsp.reproduce.result import ClaimResult
from vsp.reproduce.runs import paper_scenario, record_run
from vsp.scenario import Scenario

Array = NDArray[np.float64]

__all__ = ["SUMMARY_SECTION", "kernel_analysis", "reproduce"]

SEEDS = "[001, 000]"
CLAIM = (
    "Local minima of IBVS appear where the error lies in the kernel of L^T (dim Ker L^T = 2 for 4 points): at vsp's "
    "local minimum the residual error is in Ker L^T (its projection on the range of L is ~0) and no camera motion "
    "reduces it."
)
NUMBER = 12
SLUG = "unrealizable"
TITLE = "The local minimum is an unrealizable image motion: e in Ker L^T"
SCENARIO = "local-minimum-ibvs-current"
SCREW_SIZES = (1e-4, 1e-3, 1e-2)


class ErrorField:
    """The image error e(cMo) = s - s\\* of a scenario's points (normalized coordinates, true depths)."""

    def __init__(self, scenario: Scenario) -> None:
        self.points = scenario.target.model.points
        self.xy_star, _ = project_points(scenario.pose.desired.cMo, self.points)

    def error(self, cMo: Array) -> Array:
        """(2n,) s - s\\* at ``cMo``."""
        xy, _ = project_points(cMo, self.points)
        return (xy - self.xy_star).reshape(-1)

    def interaction(self, cMo: Array) -> Array:
        """(2n, 6) L(s, Z) at ``cMo``."""
        xy, Z = project_points(cMo, self.points)
        return point_interaction_matrix(xy, Z)


def moved(cMo: Array, screw: Array) -> Array:
    """The target pose after the camera moved by ``screw`` (v, w in the camera frame, for 1 s)."""
    return inverse(exp_se3(screw, 1.0)) @ cMo


def refine_equilibrium(field: ErrorField, cMo: Array, iterations: int = 30) -> Array:
    """Gauss-Newton on L(s, Z)^T e = 0 over the camera screw, from ``cMo`` (the Jacobian by central differences)."""
    def g(c: Array) -> Array:
        return field.interaction(c).T @ field.error(c)

    for _ in range(iterations):
        r = g(cMo)
        if float(np.linalg.norm(r)) < 1e-15:
            break
        h = 1e-7
        eye: Array = h * np.eye(6)
        J = np.column_stack([(g(moved(cMo, eye[i])) - g(moved(cMo, -eye[i]))) / (2 * h) for i in range(6)])
        step = np.asarray(np.linalg.lstsq(J, r, rcond=None)[0], dtype=np.float64)
        cMo = moved(cMo, -step)
    return cMo


@dataclass(frozen=True)
class KernelAnalysis:
    """The error at one pose against the interaction matrix there.

    Attributes
    ----------
    rank, kernel_dim:
        Rank of L (singular values above 1e-9 of the largest) and dim Ker L^T = rows - rank.
    range_fraction:
        |L L^+ e| / |e|: the part of e a camera motion can produce (0 in Ker L^T).
    gradient_cosine:
        |L^T e| / (|L|_2 |e|).
    error_px:
        Largest |s - s\\*| (pixels, x and y focal lengths).
    """

    rank: int
    kernel_dim: int
    range_fraction: float
    gradient_cosine: float
    error_px: float


def kernel_analysis(field: ErrorField, cMo: Array, px: float) -> KernelAnalysis:
    """Where the error at ``cMo`` lies relative to L(s, Z) there."""
    e = field.error(cMo)
    L = field.interaction(cMo)
    sv = np.linalg.svd(L, compute_uv=False)
    rank = int(np.sum(sv > 1e-9 * sv[0]))
    ne = float(np.linalg.norm(e))
    in_range = L @ np.linalg.lstsq(L, e, rcond=None)[0]
    return KernelAnalysis(rank, L.shape[0] - rank, float(np.linalg.norm(in_range)) / ne,
                          float(np.linalg.norm(L.T @ e)) / (float(sv[0]) * ne), float(np.abs(e).max()) * px)


def screw_sample(seed: int, count: int) -> Array:
    """(12 + count, 6) unit screws: +- each axis, then ``count`` seeded directions uniform on the unit sphere."""
    axes = np.vstack([np.eye(6), -np.eye(6)])
    u = np.random.default_rng([seed, 12]).normal(size=(count, 6))
    return np.vstack([axes, u / np.linalg.norm(u, axis=1, keepdims=True)])


def error_change(field: ErrorField, cMo: Array, screws: Array) -> Array:
    """|e|^2 after each camera screw minus |e|^2 at ``cMo`` (normalized units)."""
    e0 = float(field.error(cMo) @ field.error(cMo))
    return np.array([float(np.sum(field.error(moved(cMo, d)) ** 2)) - e0 for d in screws])


def error_hessian(field: ErrorField, cMo: Array, h: float = 1e-4) -> Array:
    """(6, 6) Hessian of 1/2 |e|^2 over the camera screw at ``cMo``, by central differences."""
    def f(d: Array) -> float:
        e = field.error(moved(cMo, d))
        return 0.5 * float(e @ e)

    H = np.empty((6, 6))
    eye = np.eye(6) * h
    for i in range(6):
        for j in range(i, 6):
            H[i, j] = H[j, i] = (f(eye[i] + eye[j]) - f(eye[i] - eye[j]) - f(-eye[i] + eye[j]) +
                                 f(-eye[i] - eye[j])) / (4 * h * h)
    return H


def reproduce(mode: str = "ideal", figures: Path | None = None, quick: bool = False) -> ClaimResult:
    """Run the local-minimum scenario in ``mode`` and analyse the error where it ends (``quick``: 100 random
    screws instead of 500)."""
    res = ClaimResult(NUMBER, SLUG, TITLE, mode, [f"paper:{SCENARIO}"])
    scenario = paper_scenario(SCENARIO, mode)
    run = record_run(scenario, label="L(s(t))")
    field = ErrorField(scenario)
    px = scenario.camera.px
    end = run.cMo[-1]
    eq = refine_equilibrium(field, end)
    res.data.update(run=run, end=end, equilibrium=eq)
    at_end, at_eq = kernel_analysis(field, end, px), kernel_analysis(field, eq, px)
    t_err, r_err = pose_error(eq, scenario.pose.desired.cMo)
    moved_m, moved_deg = pose_error(end, eq)
    res.add("status", "L(s(t)): how the run ends", run.summary.status)
    res.add("end_to_equilibrium", "run's end to the refined equilibrium",
            f"{1e3 * moved_m:.3g} mm, {moved_deg:.3g} deg")
    res.add("equilibrium_pose_error", "equilibrium: distance and rotation to the desired camera",
            f"{t_err:.3g} m, {r_err:.3g} deg", paper="far from the desired pose")
    res.add("rank", "rank of L at the equilibrium", at_eq.rank, paper="6")
    res.add("kernel_dim", "dim Ker L^T = 8 - rank L", at_eq.kernel_dim, paper="2")
    res.add("error_px", "equilibrium: largest |s - s*|", at_eq.error_px, "px", "about 1 px")
    res.add("range_fraction_end", "run's end: |L L^+ e| / |e| (part of e in the range of L)", at_end.range_fraction,
            "", "~0")
    res.add("range_fraction", "equilibrium: |L L^+ e| / |e|", at_eq.range_fraction, "", "~0")
    res.add("gradient_cosine", "equilibrium: |L^T e| / (|L| |e|)", at_eq.gradient_cosine, "", "0")
    screws = screw_sample(0, 100 if quick else 500)
    e2 = float(np.sum(field.error(eq) ** 2))
    worst: dict[float, float] = {}
    for h in SCREW_SIZES:
        d = error_change(field, eq, h * screws)
        worst[h] = float(d.min())
        res.add(f"min_change_{h:g}", f"smallest change of |e|^2 / |e|^2 over {len(screws)} screws of size {h:g}",
                worst[h] / e2, "", ">= 0 (nothing reduces it)")
    start = scenario.pose.initial.cMo
    control = float(error_change(field, start, SCREW_SIZES[1] * screws).min()) / float(np.sum(field.error(start) ** 2))
    res.add("control_min_change", f"control, at the run's start: smallest change of |e|^2 / |e|^2 (size "
            f"{SCREW_SIZES[1]:g})", control, "", "< 0 (the check can fail)")
    H = error_hessian(field, eq)
    eig = np.linalg.eigvalsh(0.5 * (H + H.T))
    res.add("hessian_min_eig", "Hessian of 1/2 |e|^2 over the screw: smallest eigenvalue", float(eig.min()))
    res.add("hessian_max_eig", "Hessian of 1/2 |e|^2: largest eigenvalue", float(eig.max()))
    res.data.update(hessian=H, changes=worst)

    res.check("L has rank 6 at the local minimum, so dim Ker L^T = 2", at_eq.rank == 6 and at_eq.kernel_dim == 2,
              f"rank {at_eq.rank}")
    res.check("the residual error is not zero there (> 0.3 px)", at_eq.error_px > 0.3, f"{at_eq.error_px:.3g} px")
    res.check("the residual lies in Ker L^T: its projection on the range of L is ~0 (< 1e-6 of |e|)",
              at_eq.range_fraction < 1e-6, f"{at_eq.range_fraction:.2e}")
    res.check("where the run stopped the error is already almost all in Ker L^T (range part < 1 %)",
              at_end.range_fraction < 0.01, f"{at_end.range_fraction:.2e}")
    res.check("no camera screw of the sample reduces |e| (every change >= 0, at each size)",
              all(w >= 0.0 for w in worst.values()),
              ", ".join(f"{h:g}: {w / e2:.2e}" for h, w in worst.items()))
    res.check("control: at the run's start the same sample finds screws that reduce |e|", control < 0.0,
              f"{control:.2e}")
    res.check("the Hessian of 1/2 |e|^2 is positive definite: a strict local minimum of the image error",
              bool(eig.min() > 0.0), f"eigenvalues {eig.min():.3g} .. {eig.max():.3g}")
    n_ok = sum(c.holds for c in res.checks)
    add_verdict(res, "local minima lie where e is in Ker L^T (dim 2 for 4 points): motions that cannot be realized",
                f"dim Ker L^T = {at_eq.kernel_dim}; range part of e {at_eq.range_fraction:.1e}; smallest change of "
                f"|e|^2 over {len(screws)} screws >= {min(worst.values()) / e2:.1e}; Hessian eigenvalues > "
                f"{eig.min():.2g}", f"{n_ok}/{len(res.checks)} checks (finite differences, with a control)",
                "reproduced" if res.holds else ("partly" if n_ok else "not reproduced"))
    if mode == "ideal":
        res.notes.append(
            f"The run ends (after its {run.summary.iterations} iterations) {1e3 * moved_m:.2g} mm and {moved_deg:.2g} "
            f"deg from the exact equilibrium (the part of e left in the range of L: {at_end.range_fraction:.1e} of "
            "|e|); there "
            f"L^T e vanishes to {at_eq.gradient_cosine:.1e} and the residual of {at_eq.error_px:.2g} px is a vector of "
            "Ker L^T. The smallest Hessian eigenvalue sets how little some screws raise the error: a strict but "
            "shallow minimum (the sampled screws' smallest increase grows as h^2).")
    if mode != "ideal":
        res.notes.append(
            f"The rendered run stops where the *measured* error (detector noise on the corners) is in the kernel of "
            f"the law's L^T; the true error there still has {at_end.range_fraction:.2g} of its norm in the range of "
            "L, and the exact equilibrium (refined on the true geometry) is the ideal one.")
    if figures is not None:
        res.figures.append(_figure(field, eq, screws, e2, figures / f"claim{NUMBER}-{SLUG}"
                                   f"{'' if mode == 'ideal' else '-' + mode}.png"))
    return res


def _figure(field: ErrorField, eq: Array, screws: Array, e2: float, path: Path) -> Path:
    from vsp.reproduce import figures as F

    fig = F.new_figure(7.5, 4.5)
    ax = fig.add_subplot(1, 1, 1)
    for k, h in enumerate(SCREW_SIZES):
        d = np.sort(error_change(field, eq, h * screws)) / e2
        ax.plot(np.arange(len(d)), d, "-", color=f"C{k}", label=f"screw size {h:g}")
    ax.set_yscale("symlog", linthresh=1e-8)
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xlabel("sampled camera screws (sorted)")
    ax.set_ylabel("change of |e|^2 / |e|^2")
    ax.set_title("At the local minimum no camera motion reduces the image error", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return F.save(fig, path)

"""Seed 003's d^* bound (Section 5, eq. (32), (37)-(38)) reconstructed with exact calibration, and its checks.

The extracted text of eq. (32) and (37)-(38) is garbled; what survives is the structure: the closed loop is
de/dt = -lambda Q e with Q = L L_hat^-1 (seed 003, eq. (26)), upper block-triangular, and condition (32) asks the
symmetric part of Q to be positive definite (V = |e|^2 / 2 then decreases); with exact calibration (dA = I,
sigma_1 = sigma_2 = 2, mu = 1 in eq. (35)-(36)) only nu = d^*/d* remains. Derivation:

1. With exact intrinsics L and L_hat differ only in the depth of the translation block, Z = rho d* against
   Z^ = rho d^* = nu Z, so L_v L_hat_v^-1 = nu I and

       Q = [[nu I, (1 - nu) M], [0, I]],     M = L_vw L_w^-1

   (:func:`closed_loop_matrix`; :func:`finite_difference_closed_loop` checks it against the law itself).
2. sym(Q) = [[nu I, (1 - nu) M / 2], [(1 - nu) M^T / 2, I]] is positive definite iff nu > 0 and its Schur
   complement nu I - (1 - nu)^2 M M^T / 4 is, i.e. iff (1 - nu)^2 |M|^2 < 4 nu (|.| the spectral norm).
3. The singular values of L_w^-1 are 1 (along u) and sinc(theta/2) <= 1, so |M| <= |L_vw|; L_vw = [p]x + q r^T with
   p = (x, y, 1), q = (x, y, 0), r = (y, -x, 0), and its largest singular value over the vision cone
   x^2 + y^2 <= tau^2 is reached on the cone's edge: sup |L_vw|^2 = K(tau) = 1 + 3 tau^2 + tau^4 (at (tau, 0):
   the column (-(1 + tau^2), 0, tau)). With theta = 0, M = L_vw, so the sup of |M|^2 is K: the bound is tight.
4. Eq. (37): K nu^2 - (2 K + 4) nu + K < 0; eq. (38): its roots, (K + 2 -+ 2 sqrt(K + 1)) / K, whose product is 1
   (the interval is symmetric under nu -> 1/nu).

The paper's example (tau = 0.364, d* = 50 cm) prints 0.24 < nu < 4.22, i.e. 12-211 cm. The same form gives those
bounds for K = 4 nu / (1 - nu)^2 = 1.66 (from 0.24) and 1.63 (from 4.22): the paper's gamma(tau)^2, its bound on
|M|^2, is about 1.63, 15 % above the tight 1.415 (:func:`implied_coupling_constant`); none of the usual bounds of
|L_vw| reproduces it (:func:`coupling_candidates`). So the reconstruction agrees with the printed example in form
(a product-1 interval) and differs in the constant: 10.8-230.5 cm against 12-211 cm, the paper's interval inside.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from vsp.features.extended_point import rotation_block, translation_block
from vsp.features.thetau import thetau_interaction_matrix
from vsp.scenario import Scenario

Array = NDArray[np.float64]


def coupling_bound_squared(tau: float) -> float:
    """K = sup |L_vw L_w^-1|^2 over reference points with x^2 + y^2 <= tau^2 and every rotation: 1 + 3 tau^2 + tau^4."""
    if not (math.isfinite(tau) and tau >= 0.0):
        raise ValueError(f"tau (tangent of the vision half-angle) must be a finite number >= 0, got {tau!r}")
    return 1.0 + 3.0 * tau**2 + tau**4


def ratio_interval_for_constant(K: float) -> tuple[float, float]:
    """The roots of K nu^2 - (2 K + 4) nu + K (eq. (38) for a coupling constant K > 0)."""
    if not (math.isfinite(K) and K > 0.0):
        raise ValueError(f"the coupling constant K must be a finite number > 0, got {K!r}")
    root = 2.0 * math.sqrt(K + 1.0)
    return (K + 2.0 - root) / K, (K + 2.0 + root) / K


def d_star_ratio_interval(tau: float) -> tuple[float, float]:
    """The open interval of nu = d^*/d* for which 2 1/2 D is globally asymptotically stable (sufficient condition,
    see the module doc) when the reference point stays within the vision cone of tangent ``tau``.

    >>> lo, hi = d_star_ratio_interval(0.364)
    >>> round(lo, 3), round(hi, 3)
    (0.217, 4.61)
    """
    return ratio_interval_for_constant(coupling_bound_squared(tau))


def d_star_interval_m(tau: float, d_star_m: float) -> tuple[float, float]:
    """The admissible estimates d^* (same unit as ``d_star_m``) for a true distance ``d_star_m``."""
    if not (math.isfinite(d_star_m) and d_star_m > 0.0):
        raise ValueError(f"the true distance d* must be > 0, got {d_star_m!r}")
    lo, hi = d_star_ratio_interval(tau)
    return lo * d_star_m, hi * d_star_m


def implied_coupling_constant(nu: float) -> float:
    """The K for which ``nu`` is a root of eq. (37): 4 nu / (1 - nu)^2 (what a printed bound implies)."""
    if nu <= 0.0 or nu == 1.0:
        raise ValueError(f"a bound of the interval is > 0 and != 1, got {nu!r}")
    return 4.0 * nu / (1.0 - nu) ** 2


def _l_vw(x: float, y: float) -> Array:
    return np.array([[x * y, -(1.0 + x * x), y], [1.0 + y * y, -x * y, -x], [-y, x, 0.0]])


def coupling_candidates(tau: float, samples: int = 181) -> dict[str, float]:
    """Sup over the vision cone of several norms of L_vw, squared: the spectral norm (the tight K), and the looser
    bounds a derivation might use (Frobenius, sqrt(|.|_1 |.|_inf), the triangle inequality on [p]x + q r^T)."""
    radii = np.linspace(0.0, tau, 25)
    angles = np.linspace(0.0, 2.0 * math.pi, samples)
    spec = fro = mixed = 0.0
    for r in radii:
        for a in angles:
            A = _l_vw(r * math.cos(a), r * math.sin(a))
            spec = max(spec, float(np.linalg.norm(A, 2)) ** 2)
            fro = max(fro, float(np.linalg.norm(A, "fro")) ** 2)
            mixed = max(mixed, float(np.linalg.norm(A, 1) * np.linalg.norm(A, np.inf)))
    return {"spectral": spec, "frobenius": fro, "sqrt(norm1 norm_inf)": mixed,
            "triangle [p]x + q r^T": (math.sqrt(1.0 + tau**2) + tau**2) ** 2}


def closed_loop_matrix(x: float, y: float, thetau: Array, nu: float, Z: float = 1.0) -> Array:
    """Q = L L_hat^-1 (6, 6) of 2 1/2 D at a reference point (x, y) of depth Z and rotation ``thetau`` (rad), with the
    law's depth Z^ = nu Z (the law's blocks: :mod:`vsp.features.extended_point`, :mod:`vsp.features.thetau`)."""
    L_w = thetau_interaction_matrix(thetau)
    top = np.hstack([translation_block(x, y) / Z, rotation_block(x, y)])
    top_hat = np.hstack([translation_block(x, y) / (nu * Z), rotation_block(x, y)])
    bottom = np.hstack([np.zeros((3, 3)), L_w])
    L, L_hat = np.vstack([top, bottom]), np.vstack([top_hat, bottom])
    return L @ np.linalg.inv(L_hat)


def min_symmetric_eigenvalue(Q: Array) -> float:
    """Smallest eigenvalue of (Q + Q^T) / 2 (> 0: |e|^2 decreases)."""
    return float(np.linalg.eigvalsh(0.5 * (Q + Q.T)).min())


def worst_case_eigenvalue(nu: float, tau: float, samples: int = 2000, seed: int = 0) -> float:
    """Smallest eigenvalue of the symmetric part of Q over reference points on the edge of the vision cone (where
    the coupling is largest) and random rotations, plus theta = 0; a brute-force check of the interval."""
    rng = np.random.default_rng(seed)
    worst = math.inf
    for k in range(samples):
        phi = rng.uniform(0.0, 2.0 * math.pi)
        r = tau * math.sqrt(rng.uniform(0.8, 1.0))
        if k % 4 == 0:
            tu = np.zeros(3)
        else:
            axis = rng.normal(size=3)
            tu = axis / np.linalg.norm(axis) * rng.uniform(0.0, math.pi * 0.999)
        worst = min(worst, min_symmetric_eigenvalue(closed_loop_matrix(r * math.cos(phi), r * math.sin(phi), tu, nu)))
    return worst


def condition_on_grid(ratios: Array, tau: float, radii: int = 6, angles: int = 24, rotations: int = 40,
                      seed: int = 1) -> Array:
    """Condition (32) with exact calibration evaluated on a grid: for each nu of ``ratios``, the smallest eigenvalue
    of sym(Q) over reference points on a polar grid of the vision cone (``radii`` x ``angles``) and ``rotations``
    seeded rotations (theta = 0 included). The condition holds at nu where the value is > 0."""
    rng = np.random.default_rng(seed)
    tus = [np.zeros(3)]
    for _ in range(rotations - 1):
        axis = rng.normal(size=3)
        tus.append(axis / np.linalg.norm(axis) * rng.uniform(0.0, 0.999 * math.pi))
    points = [(r * math.cos(a), r * math.sin(a)) for r in np.linspace(0.0, tau, radii)
              for a in np.linspace(0.0, 2.0 * math.pi, angles, endpoint=False)]
    # M = L_vw L_w^-1 for every (point, rotation); sym(Q) for each nu from it (Q as closed_loop_matrix builds it)
    M = np.array([rotation_block(x, y) @ np.linalg.inv(thetau_interaction_matrix(tu)) for x, y in points for tu in tus])
    out = np.empty(len(ratios))
    for i, nu in enumerate(np.asarray(ratios, dtype=float)):
        S = np.zeros((len(M), 6, 6))
        S[:, :3, :3] = nu * np.eye(3)
        S[:, 3:, 3:] = np.eye(3)
        S[:, :3, 3:] = 0.5 * (1.0 - nu) * M
        S[:, 3:, :3] = 0.5 * (1.0 - nu) * np.transpose(M, (0, 2, 1))
        out[i] = float(np.linalg.eigvalsh(S).min())
    return out


def grid_interval(ratios: Array, values: Array) -> tuple[float, float]:
    """The smallest and the largest nu of ``ratios`` where ``values`` (from :func:`condition_on_grid`) is > 0."""
    ok = np.asarray(ratios)[np.asarray(values) > 0.0]
    if not len(ok):
        return math.nan, math.nan
    return float(ok.min()), float(ok.max())


def finite_difference_closed_loop(scenario: Scenario, cMo: Array, step: float = 1e-6) -> tuple[Array, Array]:
    """(de/dt measured, -lambda Q e predicted) for ``scenario``'s 2 1/2 D law (its goal as the loop teaches it, its
    d^* error ``errors.depth_factor`` = nu, exact intrinsics) at the true pose ``cMo``: the law's command is applied
    for ``step`` seconds (``cMo <- exp(v step)^-1 cMo``, as the simulated robot moves) and its task error is
    differentiated; Q from :func:`closed_loop_matrix` at the law's reference point and rotation. The two agree when
    Q (the derivation's step 1) is the law's closed loop."""
    from vsp.atlas.runner import teach_goal
    from vsp.control.hybrid import Hybrid
    from vsp.control.registry import make_law
    from vsp.features.observation import Observation
    from vsp.features.points import project_points
    from vsp.geometry import exp_se3

    goal = teach_goal(scenario)
    law = make_law(scenario, goal)
    if not isinstance(law, Hybrid):
        raise ValueError(f"{scenario.name}: the closed loop is derived for law 'hybrid', not {scenario.law!r}")
    cam = scenario.camera.intrinsics
    P = goal.target.points
    idx = np.arange(len(P), dtype=np.int64)

    def measure(pose: Array) -> tuple[Array, Array, Array]:
        obs = Observation(idx, cam.to_pixels(project_points(pose, P)[0]), goal.intrinsics, goal.target)
        cmd = law.compute(obs, 0.0)
        return cmd.error, cmd.velocity, np.asarray(cmd.extras["reference_xy"], dtype=float)

    e0, v, xy = measure(cMo)
    e1, _, _ = measure(np.linalg.inv(exp_se3(v, step)) @ cMo)
    Q = closed_loop_matrix(float(xy[0]), float(xy[1]), e0[3:], scenario.errors.depth_factor)
    return (e1 - e0) / step, -float(scenario.gain) * Q @ e0

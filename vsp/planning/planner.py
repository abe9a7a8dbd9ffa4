"""Image-space path planning by potential field (Mezouar & Chaumette 2000, seed 002, Sections 2 and 3).

Configuration
    Y = (t, theta-u) of the current camera c relative to the desired camera c*: ``t = c*tc`` and theta-u of
    ``c*Rc`` (seed Section 2). For an unknown planar target only ``t / d*`` is known (Section 3.2) and Y = (t/d*,
    theta-u). The path starts at Y_i (from the initial and desired images) and ends at Y = 0.

Steps
    Y_{k+1} = Y_k + eps F(Y_k) / ||F(Y_k)|| (seed eq. (1)) with F = F_a + F_r (:mod:`vsp.planning.potential`),
    F_r = -M^T L^T (dV_r/ds)^T. M is the Jacobian from Y to the camera velocity screw, T = M dY/dt (seed, after
    eq. (4), and eq. (10) for the planar target):

        M = [[d c*Rc^T, 0], [0, L_w^-1]],
        L_w = I + theta/2 [u]x + (1 - sinc(theta) / sinc^2(theta/2)) [u]x^2,

    with d = 1 for a known target (t in metres) and d = d^* for the planar target (t in units of d*). The sign of
    the [u]x term is the one for theta-u of c*Rc with the angular velocity in the current frame (checked against
    finite differences in ``tests/test_planning.py``).

Images along the path
    Known target: the model seen from Y_k, ``X = c*Rc^T (X* - t)`` (seed Section 2, "2D trajectories").
    Planar target: x_k ~ H_k x* with H_k = c*Rc^T - c*Rc^T (t/d*) n*^T (seed eq. (11)); the depths are
    Z = rho d^* with rho = (H_k x*)_z / (n*^T x*) (seed eq. (8)). For the planar target d^* enters only L and M and
    cancels in L M, so the planned image trajectories do not depend on d^* (seed Section 3.2, "Influence of d*").

Output
    :class:`PlannedPath` (one sample per step) and, resampled at the camera rate by :func:`resample_in_time`,
    :class:`TimedPlan` with the planned pixels s*(t) and depths Z*(t) of every point.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vsp.camera import CameraIntrinsics
from vsp.planning.potential import ImageBorderPotential, attractive_force, repulsive_force
from vsp.planning.scene import PlanningScene, configuration_jacobian, pixel_jacobian

log = logging.getLogger(__name__)

Array = NDArray[np.float64]


class PlanningError(RuntimeError):
    """The planner cannot produce a path (bad start or goal, local minimum, too many steps)."""


# ----------------------------------------------------------------------------------------------------------------
# Configuration and its Jacobian


@dataclass(frozen=True)
class PlannerSettings:
    """Parameters of the potential-field planner.

    Attributes
    ----------
    alpha:
        Weight of the attractive potential (the repulsive one has weight 1).
    step:
        eps, the length of one step in Y (metres or d* units, and radians, mixed as in the seed).
    max_steps:
        The planner gives up (local minimum) after this many steps.
    margin_px:
        Planned points stay at least this far inside the image border (the barrier of V_r).
    influence_px:
        V_r acts within this distance beyond the barrier (capped for each point and border at the desired image,
        so that Y = 0 stays the minimum of V_a + V_r).
    max_turn_deg:
        A step is shortened while the force at its end turns by more than this from its direction.
    repulsive:
        False: the ablation of seed 002's Fig. 4c, the attractive force alone (F = -alpha Y, a straight path in Y)
        and no barrier: planned points may leave the image (the desired image is still checked against the margin).
    """

    alpha: float = 100.0
    step: float = 0.01
    max_steps: int = 5000
    margin_px: float = 10.0
    influence_px: float = 80.0
    max_turn_deg: float = 5.0
    repulsive: bool = True

    def __post_init__(self) -> None:
        for name in ("alpha", "step", "influence_px", "max_turn_deg"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"planner {name} must be > 0, got {value}")
        if not (math.isfinite(self.margin_px) and self.margin_px >= 0.0):
            raise ValueError(f"planner margin_px must be >= 0, got {self.margin_px}")
        if self.max_steps < 1:
            raise ValueError(f"planner max_steps must be >= 1, got {self.max_steps}")


@dataclass
class PlannedPath:
    """The planner's output, one sample per step k = 0..K (Y_0 = Y_i, Y_K = 0).

    Attributes
    ----------
    Y:
        (K+1, 6) configurations.
    xy, uv:
        (K+1, n, 2) normalized and pixel coordinates of every point.
    depth:
        (K+1, n) depths Z (metres; for the planar target rho times the d^* estimate).
    repulsive_steps:
        Number of steps where the repulsive force was non-zero.
    min_margin_px:
        Smallest distance of a planned point to the image border.
    """

    Y: Array
    xy: Array
    uv: Array
    depth: Array
    repulsive_steps: int
    min_margin_px: float

    @property
    def steps(self) -> int:
        return len(self.Y) - 1


def _border_potential(
    intrinsics: CameraIntrinsics, settings: PlannerSettings, uv_goal: Array
) -> ImageBorderPotential:
    potential = ImageBorderPotential(intrinsics.width, intrinsics.height, settings.margin_px, settings.influence_px)
    d_goal = potential.distances(uv_goal)
    if np.any(d_goal <= 0.0):
        j = int(np.argmin(d_goal.min(axis=1)))
        raise PlanningError(
            f"the desired image has point {j} at {intrinsics.border_margin(uv_goal[j:j + 1]):.1f} px from the border, "
            f"closer than planning.margin_px = {settings.margin_px}"
        )
    return potential.capped_at(uv_goal)


def planning_force(
    scene: PlanningScene,
    Y: Array,
    uv: Array,
    intrinsics: CameraIntrinsics,
    potential: ImageBorderPotential,
    alpha: float,
    image: tuple[Array, Array] | None = None,
) -> tuple[Array, bool]:
    """F(Y) = F_a + F_r = -alpha Y - M^T L^T (dV_r/ds)^T (seed 002, eq. (2) and the force after eq. (3)).

    Parameters
    ----------
    uv:
        (n, 2) the pixels of the points at Y (``scene.image(Y)`` through ``intrinsics``).
    image:
        ``scene.image(Y)`` when already computed.

    Returns
    -------
    force, repulsive
        The 6-vector F and whether the repulsive force is non-zero.
    """
    F = attractive_force(Y, alpha)
    g = potential.gradient(uv)
    if not np.any(g != 0.0):
        return F, False
    return F + repulsive_force(g, pixel_jacobian(scene, Y, intrinsics, image)), True


def plan_path(
    scene: PlanningScene, Y_initial: ArrayLike, intrinsics: CameraIntrinsics, settings: PlannerSettings
) -> PlannedPath:
    """Plan Y_0 = Y_i ... Y_K = 0 by normalized gradient steps Y_{k+1} = Y_k + eps_k F / ||F|| (seed 002, eq. (1)).

    eps_k is ``settings.step`` (or twice the previous step when that was shorter), halved (down to 1/1024 of
    ``step``) while the step would put a point on or beyond the
    barrier or behind the camera, or while the force at the new configuration turns by more than
    ``settings.max_turn_deg`` from the step's direction. The second rule keeps the path from zig-zagging across
    the valley where the attractive and repulsive forces balance (a fixed-length step overshoots it at every step,
    and a zig-zag path in Y is a jagged image trajectory that the tracking cannot follow). When ||Y_k|| <= eps the
    last step goes to Y = 0.

    Raises
    ------
    PlanningError
        When the initial or the desired image has a point within ``margin_px`` of the border, when the planner
        stalls (a local minimum of V_a + V_r) or does not reach Y = 0 within ``max_steps``.
    """
    Y = np.asarray(Y_initial, dtype=float).reshape(6).copy()
    if not np.all(np.isfinite(Y)):
        raise PlanningError(f"the initial configuration is not finite: {Y}")
    xy_goal, Z_goal = scene.image(np.zeros(6))
    if np.any(Z_goal <= 0.0):
        raise PlanningError("a target point is behind the desired camera")
    potential = _border_potential(intrinsics, settings, intrinsics.to_pixels(xy_goal))
    focal = np.array([intrinsics.px, intrinsics.py])
    centre = np.array([intrinsics.u0, intrinsics.v0])

    def sample(Yk: Array) -> tuple[Array, Array, Array] | None:
        xy, Z = scene.image(Yk)
        if not (Z.min() > 0.0 and np.isfinite(xy).all()):
            return None
        uv = xy * focal + centre  # intrinsics.to_pixels, without its per-call overhead
        if settings.repulsive and not potential.admissible(uv):
            return None
        return xy, Z, uv

    def force(Yk: Array, uv: Array, image: tuple[Array, Array]) -> tuple[Array, bool]:
        if not settings.repulsive:
            return attractive_force(Yk, settings.alpha), False
        return planning_force(scene, Yk, uv, intrinsics, potential, settings.alpha, image)

    first = sample(Y)
    if first is None:
        xy, Z = scene.image(Y)
        where = "a point is behind the camera" if np.any(Z <= 0.0) else (
            f"a point is {intrinsics.border_margin(intrinsics.to_pixels(xy)):.1f} px from the border, closer than "
            f"planning.margin_px = {settings.margin_px}"
        )
        raise PlanningError(f"cannot plan from the initial image: {where}")
    Ys, xys, Zs, uvs = [Y.copy()], [first[0]], [first[1]], [first[2]]
    eps = settings.step
    min_length = eps / 1024.0
    cos_max_turn = math.cos(math.radians(settings.max_turn_deg))
    F, repulsive = force(Y, first[2], (first[0], first[1]))
    repulsive_steps = 0
    reached = False
    length = eps
    for _ in range(settings.max_steps):
        if math.sqrt(float(Y @ Y)) <= eps:
            final = sample(np.zeros(6))
            assert final is not None  # the goal was checked admissible above
            Y = np.zeros(6)
            Ys.append(Y.copy())
            xys.append(final[0])
            Zs.append(final[1])
            uvs.append(final[2])
            reached = True
            break
        norm = math.sqrt(float(F @ F))
        if not (math.isfinite(norm) and norm > 0.0):
            raise PlanningError(f"the planning force vanished at ||Y|| = {np.linalg.norm(Y):.3g} (a local minimum)")
        direction = F / norm
        repulsive_steps += int(repulsive)
        length = min(eps, 2.0 * length)  # grow back after shortened steps
        while True:
            candidate = Y + length * direction
            nxt = sample(candidate)
            if nxt is not None:
                F_next, rep_next = force(candidate, nxt[2], (nxt[0], nxt[1]))
                n_next = math.sqrt(float(F_next @ F_next))
                turn_ok = n_next > 0.0 and float(F_next @ direction) >= cos_max_turn * n_next
                if turn_ok or length <= min_length:
                    break
            elif length <= min_length:
                raise PlanningError(
                    f"the planner is stuck against the image border at ||Y|| = {np.linalg.norm(Y):.3g}"
                )
            length *= 0.5
        Y, F, repulsive = candidate, F_next, rep_next
        Ys.append(Y.copy())
        xys.append(nxt[0])
        Zs.append(nxt[1])
        uvs.append(nxt[2])
    if not reached:
        raise PlanningError(
            f"the planner did not reach the goal in planning.max_steps = {settings.max_steps} steps "
            f"(||Y|| = {np.linalg.norm(Y):.3g} left; a local minimum of the potential? try a larger alpha "
            f"or a smaller influence_px)"
        )
    uv_all = np.array(uvs)
    return PlannedPath(
        Y=np.array(Ys),
        xy=np.array(xys),
        uv=uv_all,
        depth=np.array(Zs),
        repulsive_steps=repulsive_steps,
        min_margin_px=intrinsics.border_margin(uv_all.reshape(-1, 2)),
    )


# ----------------------------------------------------------------------------------------------------------------
# Time


def min_jerk(tau: ArrayLike) -> Array:
    """The time scaling 10 tau^3 - 15 tau^4 + 6 tau^5 on [0, 1]: zero velocity and acceleration at both ends."""
    x = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    return x**3 * (10.0 - 15.0 * x + 6.0 * x**2)


@dataclass
class TimedPlan:
    """The planned trajectories sampled at the camera rate: t_k = k dt, k = 0..N-1, t_{N-1} >= duration.

    Attributes
    ----------
    t:
        (N,) times (s since the start of the plan).
    Y:
        (N, 6) configurations.
    xy, uv:
        (N, n, 2) planned normalized and pixel coordinates s*(t_k) of every point.
    depth:
        (N, n) planned depths Z*(t_k) (metres; planar target: rho times the d^* estimate).
    duration:
        The time the plan takes (s).
    path:
        The planner's step-by-step output.
    image_size:
        (width, height) of the image the pixels refer to.
    """

    t: Array
    Y: Array
    xy: Array
    uv: Array
    depth: Array
    duration: float
    path: PlannedPath

    image_size: tuple[int, int]

    @property
    def min_margin_px(self) -> float:
        """Smallest distance of a planned point to the image border over the resampled trajectories."""
        w, h = self.image_size
        u, v = self.uv[..., 0], self.uv[..., 1]
        return float(min(u.min(), (w - 1) - u.max(), v.min(), (h - 1) - v.max()))

    def at(self, t: float) -> tuple[Array, Array]:
        """s*(t) (normalized, (n, 2)) and Z*(t) ((n,)), linearly interpolated; held at the ends."""
        if t <= self.t[0]:
            return self.xy[0], self.depth[0]
        if t >= self.t[-1]:
            return self.xy[-1], self.depth[-1]
        dt = self.t[1] - self.t[0]
        k = min(int(t // dt), len(self.t) - 2)
        w = (t - self.t[k]) / dt
        return (1.0 - w) * self.xy[k] + w * self.xy[k + 1], (1.0 - w) * self.depth[k] + w * self.depth[k + 1]


def resample_in_time(
    path: PlannedPath, scene: PlanningScene, intrinsics: CameraIntrinsics, duration_s: float, dt: float
) -> TimedPlan:
    """Spread the planned path over ``duration_s`` seconds at the camera period ``dt``.

    The arc length along the path in Y grows as ``min_jerk(t / duration)``, so the planned motion starts and stops
    with zero velocity; Y(t) is interpolated linearly between the steps and projected by ``scene``.
    """
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise ValueError(f"duration_s must be > 0, got {duration_s}")
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be > 0, got {dt}")
    seg = np.linalg.norm(np.diff(path.Y, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    n_samples = int(math.ceil(duration_s / dt - 1e-9)) + 1
    t = np.arange(n_samples, dtype=np.float64) * dt
    s = arc[-1] * min_jerk(t / duration_s)
    Y = np.stack([np.interp(s, arc, path.Y[:, i]) for i in range(6)], axis=1)
    Y[-1] = path.Y[-1]
    xy = np.empty((n_samples, path.xy.shape[1], 2))
    depth = np.empty((n_samples, path.xy.shape[1]))
    for k in range(n_samples):
        xy[k], depth[k] = scene.image(Y[k])
    return TimedPlan(
        t=t, Y=Y, xy=xy, uv=intrinsics.to_pixels(xy), depth=depth, duration=float(duration_s), path=path,
        image_size=(intrinsics.width, intrinsics.height),
    )


def planned_camera_velocities(plan: TimedPlan, scene: PlanningScene) -> Array:
    """(N-1, 6) the camera screw (v, w) the plan asks for over each period, T = M(Y) dY/dt at the mid-period."""
    dt = float(plan.t[1] - plan.t[0])
    dY = np.diff(plan.Y, axis=0) / dt
    Y_mid = 0.5 * (plan.Y[1:] + plan.Y[:-1])
    return np.array([configuration_jacobian(y, scene.translation_scale) @ d for y, d in zip(Y_mid, dY, strict=False)])


def plan_image_trajectories(
    scene: PlanningScene,
    Y_initial: ArrayLike,
    intrinsics: CameraIntrinsics,
    settings: PlannerSettings,
    duration_s: float,
    dt: float,
) -> TimedPlan:
    """:func:`plan_path` then :func:`resample_in_time`: the planned image trajectories s*(t) at the camera rate."""
    path = plan_path(scene, Y_initial, intrinsics, settings)
    log.debug("planned %d steps (%d with repulsion), min margin %.1f px", path.steps, path.repulsive_steps,
              path.min_margin_px)
    return resample_in_time(path, scene, intrinsics, duration_s, dt)

"""Claim 3 (seed 001 Section 3): PBVS on a planar target, sensitivity of the pose, and so of the camera trajectory,
to image noise.

The scene: one 16 cm tag seen from 1.5 m, 30-45 deg off the desired view (0.5 m, fronto-parallel); PBVS with the
pose of the known target estimated (vpPose) in every frame. Two measurements per noise level:

- the *estimated pose* at the initial view under repeated noise draws (static: the same true pose): RMS translation
  and rotation error, largest rotation error, and how often the estimate flips (rotation error above 10 deg, the
  planar target's second pose);
- the *camera trajectory* over repeated seeded runs: RMS distance of the camera centre from the noise-free
  trajectory, largest over the run and at the end; the same for IBVS (L(s(t)), depth from the same pose) as the
  yardstick.

Ideal mode: Gaussian noise on the corner pixels (``errors.pixel_noise_std``); rendered mode: Gaussian noise on the
rendered grey levels (``errors.image_noise_std``), measured through the tag detector.

Scenario: ``paper:pbvs-noise`` (its own noise level: 0.5 px); levels and seeds vary ``[errors]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from vsp.features.points import project_points
from vsp.geometry import inverse, pose_error
from vsp.reproduce.result import ClaimResult
from vsp.reproduce.runs import TracedRun, paper_scenario, trace_run
from vsp.scenario import Scenario

Array = NDArray[np.float64]

SEEDS = "[001]"
CLAIM = (
    "PBVS with a planar target: sensitivity of the estimated pose, and so of the camera trajectory, to "
    "image noise (trajectory scatter for several noise levels over repeated seeded runs). "
)
NUMBER = 3
SLUG = "pbvs-noise"
TITLE = "PBVS: pose and trajectory sensitivity to image noise (planar target)"
SCENARIO = "pbvs-noise"
FLIP_DEG = 10.0

IDEAL_LEVELS = (0.0, 0.5, 1.0, 2.0)  # px, on the corners
RENDERED_LEVELS = (0.0, 8.0, 16.0, 32.0)  # grey levels, on the image


@dataclass(frozen=True)
class StaticScatter:
    """Pose estimates of one true pose under repeated noise draws."""

    translation_rms_mm: float
    rotation_rms_deg: float
    rotation_max_deg: float
    flip_fraction: float
    draws: int


def static_scatter(scenario: Scenario, level: float, draws: int, seed: int = 0) -> StaticScatter:
    """Scatter of the pose estimated at the initial view: ``level`` px of Gaussian noise on the corners (ideal mode)
    or grey levels on the rendered image (rendered mode), ``draws`` repetitions."""
    from vsp._core import estimate_pose  # native (vpPose), loaded at first use

    cMo = scenario.pose.initial.cMo
    cam = scenario.camera.intrinsics
    P = scenario.target.model.points
    errors = []
    if scenario.features == "ideal":
        rng = np.random.default_rng([seed, 4])
        xy, _ = project_points(cMo, P)
        uv = cam.to_pixels(xy)
        for _ in range(draws):
            M, _ = estimate_pose(P, uv + rng.normal(0.0, level, uv.shape), cam.px, cam.py, cam.u0, cam.v0)
            errors.append(pose_error(M, cMo))
    else:
        from vsp.source.synthetic import SyntheticCamera
        from vsp.tracker.apriltag import TagTracker

        tr = scenario.tracker
        for k in range(draws):
            camera = SyntheticCamera(cam, scenario.target.model, image_noise_std=level, seed=seed * 1000 + k)
            tracker = TagTracker(scenario.target.family, tr.quad_decimate, tr.quad_sigma, tr.threads,
                                 tr.refine_edges, tr.decode_sharpening)
            idx, uv = tracker.detect(camera.render(cMo)).model_points(scenario.target.model)
            if len(idx) < 4:
                continue
            M, _ = estimate_pose(P[idx], uv, cam.px, cam.py, cam.u0, cam.v0)
            errors.append(pose_error(M, cMo))
    e = np.array(errors) if errors else np.full((1, 2), np.nan)
    return StaticScatter(
        translation_rms_mm=1e3 * float(np.sqrt(np.mean(e[:, 0] ** 2))),
        rotation_rms_deg=float(np.sqrt(np.mean(e[:, 1] ** 2))),
        rotation_max_deg=float(np.max(e[:, 1])),
        flip_fraction=float(np.mean(e[:, 1] > FLIP_DEG)),
        draws=len(errors),
    )


def camera_paths(runs: list[TracedRun]) -> Array:
    """(runs, n, 3) camera centres in the target frame, all runs cut to the shortest one."""
    n = min(len(r.wMc) for r in runs)
    out = []
    for r in runs:
        oMc = inverse(r.scenario.pose.initial.cMo) @ r.wMc[:n]
        out.append(oMc[:, :3, 3])
    return np.array(out)


def scatter_from(reference: Array, paths: Array) -> Array:
    """(n,) RMS over runs of the distance of ``paths`` (runs, n, 3) from ``reference`` (n, 3)."""
    n = min(len(reference), paths.shape[1])
    d = np.linalg.norm(paths[:, :n] - reference[None, :n], axis=2)
    return np.sqrt(np.mean(d ** 2, axis=0))


def _noisy(scenario: Scenario, level: float, seed: int) -> Scenario:
    if scenario.features == "ideal":
        errors = {"pixel_noise_std": level, "image_noise_std": 0.0, "seed": seed}
    else:
        errors = {"pixel_noise_std": 0.0, "image_noise_std": level, "seed": seed}
    return scenario.replace(errors={**scenario.to_dict()["errors"], **errors})


def reproduce(mode: str = "ideal", figures: Path | None = None, quick: bool = False) -> ClaimResult:
    """Static pose scatter and trajectory scatter of PBVS (and IBVS) for several noise levels, seeded runs."""
    res = ClaimResult(NUMBER, SLUG, TITLE, mode, [f"paper:{SCENARIO}"])
    base = paper_scenario(SCENARIO, mode)
    if mode == "ideal":
        levels = (IDEAL_LEVELS[0], IDEAL_LEVELS[-1]) if quick else IDEAL_LEVELS
        seeds, draws, iterations, unit = (3 if quick else 8), (100 if quick else 300), (150 if quick else 300), "px"
    else:
        levels = RENDERED_LEVELS
        seeds, draws, iterations, unit = 2, (10 if quick else 30), (150 if quick else 240), "grey"
    base = base.replace(max_iterations=iterations)
    ibvs = base.replace(law="ibvs", interaction="current", depth="pose")
    res.add("levels", "noise levels 0, 1, 2, 3 (ideal: on the corners, px; rendered: on the image, grey levels)",
            ", ".join(f"{x:g}" for x in levels), unit)
    res.add("seeds", "seeded runs per level and law", seeds)
    paths: dict[str, dict[float, Array]] = {"pbvs": {}, "ibvs": {}}
    for law, scenario in (("pbvs", base), ("ibvs", ibvs)):
        for level in levels:
            n_seeds = 1 if level == 0.0 else seeds
            runs = [trace_run(_noisy(scenario, level, seed)) for seed in range(n_seeds)]
            paths[law][level] = camera_paths(runs)
    res.data["paths"] = paths
    res.data["levels"] = levels
    reference = {law: paths[law][0.0][0] for law in paths}
    statics = {}
    for i, level in enumerate(levels[1:], start=1):
        st = static_scatter(base, level, draws)
        statics[level] = st
        sp = scatter_from(reference["pbvs"], paths["pbvs"][level])
        si = scatter_from(reference["ibvs"], paths["ibvs"][level])
        at = f"noise level {i}"
        res.add(f"static_t_{i}", f"{at}: pose estimate at the start, RMS translation error", st.translation_rms_mm,
                "mm")
        res.add(f"static_r_{i}", f"{at}: pose estimate at the start, RMS rotation error", st.rotation_rms_deg, "deg")
        res.add(f"static_rmax_{i}", f"{at}: pose estimate at the start, largest rotation error", st.rotation_max_deg,
                "deg")
        res.add(f"static_flip_{i}", f"{at}: estimates more than {FLIP_DEG:g} deg off (flips)",
                100.0 * st.flip_fraction, "%")
        res.add(f"pbvs_scatter_max_{i}", f"{at}: PBVS camera-path scatter, largest over the run", 1e3 * float(sp.max()),
                "mm")
        res.add(f"pbvs_scatter_end_{i}", f"{at}: PBVS camera-path scatter at the end", 1e3 * float(sp[-1]), "mm")
        res.add(f"ibvs_scatter_max_{i}", f"{at}: IBVS camera-path scatter, largest over the run", 1e3 * float(si.max()),
                "mm")
    res.data["static"] = statics
    top = levels[-1]
    sp_top = float(scatter_from(reference["pbvs"], paths["pbvs"][top]).max())
    si_top = float(scatter_from(reference["ibvs"], paths["ibvs"][top]).max())
    path_len = float(np.sum(np.linalg.norm(np.diff(reference["pbvs"], axis=0), axis=1)))
    res.add("pbvs_path_length", "noise-free PBVS camera path length", path_len, "m")
    res.add("scatter_ratio", f"noise level {len(levels) - 1}: PBVS / IBVS camera-path scatter",
            sp_top / si_top if si_top else math.nan, "", "PBVS: very different results")
    scat = [float(scatter_from(reference["pbvs"], paths["pbvs"][lv]).max()) for lv in levels[1:]]
    res.check("the estimated pose scatters with image noise (RMS rotation error above 0.5 deg at the top level)",
              statics[top].rotation_rms_deg > 0.5, f"{statics[top].rotation_rms_deg:.3g} deg, "
              f"{statics[top].translation_rms_mm:.3g} mm")
    res.check("PBVS camera paths scatter more with more noise",
              all(b > a for a, b in zip(scat, scat[1:], strict=False)),
              ", ".join(f"{1e3 * x:.3g} mm" for x in scat))
    res.check("PBVS camera paths scatter more than IBVS ones under the same noise", sp_top > si_top,
              f"{1e3 * sp_top:.3g} mm vs {1e3 * si_top:.3g} mm")
    res.check("the scatter is a large part of the path (> 5% of its length): 'very different results'",
              sp_top > 0.05 * path_len, f"{1e3 * sp_top:.3g} mm over a {path_len:.3g} m path")
    if mode == "ideal":
        st = statics[top]
        res.notes.append(
            f"The pose estimate is as fragile as seed 001 says: at {top:g} {unit} of noise on a 16 cm "
            "square 1.5 m away, "
            f"RMS errors of {st.translation_rms_mm:.3g} mm and {st.rotation_rms_deg:.3g} deg, up to "
            f"{st.rotation_max_deg:.3g} deg, {100 * st.flip_fraction:.0f}% of the estimates flipped to the planar "
            "target's other pose. The camera trajectory is not: with noise drawn anew every frame the closed loop "
            f"averages it (gain {base.gain:g}/s at {base.camera.rate_hz:g} Hz: each frame moves the camera by "
            f"{100 * base.gain / base.camera.rate_hz:.2g}% of the error), and the PBVS paths stay within "
            f"{1e3 * sp_top:.3g} mm of the noise-free one over a {path_len:.3g} m path - less than IBVS's "
            f"{1e3 * si_top:.3g} mm under the same noise (IBVS here takes Z from the same pose estimate). "
            "'Very different "
            "results' are not reproduced with independent per-frame noise.")
    if mode == "rendered":
        res.notes.append(
            "Grey-level noise on rendered frames reaches the corners much attenuated (the detector fits each corner "
            "to whole edges): the pose scatter is a small fraction of the ideal-mode one at comparable settings.")
    res.verdict_from_checks("PBVS on a planar target: the estimated pose is sensitive to image noise",
                            "the estimated pose scatters")
    res.verdict_from_checks("... and so the camera trajectory: 'very different results'", "the scatter is a large part")
    if figures is not None:
        from vsp.reproduce import plots

        res.figures.append(plots.pbvs_noise(base, paths, statics, levels, unit,
                                            figures / f"claim3-{SLUG}{'' if mode == 'ideal' else '-' + mode}.png",
                                            scatter_from=scatter_from))
    return res

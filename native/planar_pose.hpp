// The pose of a planar target (z = 0 in its frame) from normalized image points, run by run over a batch.
// The one implementation behind vsp.features.planar_pose.planar_poses (see that module for the method).
#pragma once

#include <cstddef>
#include <cstdint>

namespace vsp {

// Why a run has no pose; the Python entry point maps these to its messages.
enum PlanarPoseStatus : int {
  kPlanarPoseOk = 0,
  kPlanarPoseTooFewPoints = 1, // fewer than 4 points
  kPlanarPoseDegenerate = 2,   // the points do not determine a pose in front of the camera (or are not finite)
};

struct GaussNewtonStop {
  double step_tol;    // a run stops after a step below this (max |v|, m and rad)
  int max_iterations; // Gauss-Newton steps at most
};

// points_o: m x 3 (row-major, target frame, z = 0); xy: n_runs x m x 2 (normalized coordinates); cMo: n_runs x 4 x 4
// (row-major, written; all nan for a run that fails); status: n_runs (written). Each run is computed on its own, so
// its result does not depend on the others. Touches no Python object (call it without the GIL).
void planar_poses(const double *points_o, size_t m, const double *xy, size_t n_runs, GaussNewtonStop stop,
                  double *cMo, int32_t *status);

} // namespace vsp

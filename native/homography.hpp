// Planar homographies: estimation from point correspondences (normalised DLT, RANSAC) and the decomposition of a
// Euclidean homography H = R + (t / d*) n*^T into its motion and plane solutions.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace vsp {

using Mat3 = std::array<double, 9>; // row-major 3x3
using Vec3 = std::array<double, 3>;

// Estimates G with p ~ G p_star from n >= 4 correspondences (each n x 2, row-major), normalised DLT (Hartley).
// Throws std::invalid_argument on degenerate input (coincident or collinear points, rank-deficient system).
Mat3 homography_dlt(const double *p_star, const double *p, std::size_t n);

struct RansacParams {
  double threshold = 2.0;     // inlier when |p - G p_star| < threshold (same unit as p)
  int max_iterations = 2000;
  double confidence = 0.999;
  uint64_t seed = 0;
};

struct RobustHomography {
  Mat3 G;
  std::vector<uint8_t> inliers;
  int iterations = 0;
};

// RANSAC on minimal 4-point samples (samples with three collinear points are skipped), then normalised DLT on the
// consensus set, twice (the inliers re-measured with the refit). Throws std::runtime_error without a consensus of
// min(n, 5) correspondences (a 4-point sample always explains itself).
RobustHomography homography_ransac(const double *p_star, const double *p, std::size_t n, const RansacParams &params);

// Transfer error |p - G p_star| of every correspondence.
std::vector<double> transfer_errors(const Mat3 &G, const double *p_star, const double *p, std::size_t n);

struct HomographySolution {
  Mat3 R;          // cRc*
  Vec3 t_over_d;   // c t c* / d*
  Vec3 n_star;     // unit normal of the plane in c*, pointing from the camera to the plane (n*^T X* = d* > 0)
  int violations;  // correspondences seen behind the camera in either view with this solution
};

struct HomographyDecomposition {
  Mat3 H;          // the input scaled so that its middle singular value is 1 and (H x*)_z > 0 on the points
  std::vector<HomographySolution> solutions; // best first (see homography.cpp)
  bool pure_rotation = false; // t = 0: n* is not observable (reported as the reference normal, or the z axis)
};

// x_star, x: n >= 1 correspondences (n x 2, normalised coordinates) used for the visibility test;
// n_ref: optional reference normal (nullptr: the optical axis of c*).
HomographyDecomposition decompose_homography(const Mat3 &H, const double *x_star, const double *x, std::size_t n,
                                             const double *n_ref);

// True when R is a rotation: orthonormal within 1e-6 and det > 0.
bool is_rotation(const Mat3 &R);

// One run's homography between its desired and current image: p ~ G p_star estimated by normalised DLT from pixels,
// H = A^-1 G A with the intrinsics A, decomposed with the run's reference normal; solutions[0] is the best.
struct RunHomography {
  bool ok = false;
  std::string error;  // why ok is false (the exception's message)
  HomographyDecomposition decomposition;
};

// The homographies of n_runs runs: p_star (m x 2) the desired pixels shared by the runs, p (n_runs x m x 2) each
// run's current pixels, intrinsics (px, py, u0, v0), n_ref (n_runs x 3) each run's reference normal (a NaN first
// entry: the optical axis). Each run on its own (an exception ends that run's estimate only); no Python objects.
std::vector<RunHomography> run_homographies(const double *p_star, const double *p, std::size_t m,
                                            std::size_t n_runs, const double intrinsics[4], const double *n_ref);

} // namespace vsp

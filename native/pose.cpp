#include "pose.hpp"

#include <cmath>
#include <stdexcept>

#include <visp3/core/vpPoint.h>
#include <visp3/vision/vpPose.h>

namespace vsp {

PoseResult estimate_pose(const double *object_points, const double *image_points, size_t n, const Intrinsics &cam)
{
  if (n < 4) {
    throw std::invalid_argument("pose estimation needs at least 4 points, got " + std::to_string(n));
  }
  if (!(cam.px > 0 && cam.py > 0) || !std::isfinite(cam.u0) || !std::isfinite(cam.v0)) {
    throw std::invalid_argument("intrinsics: px and py must be > 0 and u0, v0 finite");
  }
  vpPose pose;
  for (size_t i = 0; i < n; ++i) {
    vpPoint p(object_points[3 * i], object_points[3 * i + 1], object_points[3 * i + 2]);
    p.set_x((image_points[2 * i] - cam.u0) / cam.px);
    p.set_y((image_points[2 * i + 1] - cam.v0) / cam.py);
    pose.addPoint(p);
  }
  PoseResult result;
  bool ok = false;
  try {
    // Linear initialisation (Dementhon and Lagrange, the one with the lower residual), then virtual visual servoing.
    vpHomogeneousMatrix cMo_dementhon, cMo_lagrange;
    bool ok_d = pose.computePose(vpPose::DEMENTHON, cMo_dementhon);
    bool ok_l = pose.computePose(vpPose::LAGRANGE, cMo_lagrange);
    double r_d = ok_d ? pose.computeResidual(cMo_dementhon) : INFINITY;
    double r_l = ok_l ? pose.computeResidual(cMo_lagrange) : INFINITY;
    if (ok_d || ok_l) {
      result.cMo = (r_d <= r_l) ? cMo_dementhon : cMo_lagrange;
      ok = pose.computePose(vpPose::VIRTUAL_VS, result.cMo);
    }
  } catch (const vpException &e) {
    throw std::runtime_error(std::string("pose estimation failed: ") + e.getMessage());
  }
  if (!ok) {
    throw std::runtime_error("pose estimation failed: no solution for these correspondences");
  }
  // RMS reprojection error in pixels.
  double sum = 0.0;
  for (size_t i = 0; i < n; ++i) {
    vpPoint p(object_points[3 * i], object_points[3 * i + 1], object_points[3 * i + 2]);
    p.track(result.cMo);
    double du = (p.get_x() * cam.px + cam.u0) - image_points[2 * i];
    double dv = (p.get_y() * cam.py + cam.v0) - image_points[2 * i + 1];
    sum += du * du + dv * dv;
  }
  result.residual_px = std::sqrt(sum / static_cast<double>(n));
  return result;
}

} // namespace vsp

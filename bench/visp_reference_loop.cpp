// ViSP's own closed loop, the reference vsp's batch speed is compared with (bench/bench_visp_reference.py):
//   vpImageSimulator (bilinear) -> vpDetectorAprilTag (decimate 1, with pose) -> vpServo (IBVS, CURRENT)
//   -> vpSimulatorCamera, for a fixed number of iterations, no display, no recording.
//
// Usage: visp_reference_loop TEXTURE.pgm [ITERATIONS]
// TEXTURE: a square grey image of one tag36h11 (id 0) with a one-cell white margin (10 x 10 cells; the black
// square, 8 cells, is the tag's 16 cm). Prints its pinned settings, then one line "result: {json}".
// Built by bench/CMakeLists.txt against the system's ViSP; not part of the vsp package.

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <vector>

#include <visp3/core/vpCameraParameters.h>
#include <visp3/core/vpHomogeneousMatrix.h>
#include <visp3/core/vpImage.h>
#include <visp3/core/vpPixelMeterConversion.h>
#include <visp3/core/vpThetaUVector.h>
#include <visp3/detection/vpDetectorAprilTag.h>
#include <visp3/io/vpImageIo.h>
#include <visp3/robot/vpImageSimulator.h>
#include <visp3/robot/vpSimulatorCamera.h>
#include <visp3/visual_features/vpFeaturePoint.h>
#include <visp3/vs/vpServo.h>

namespace {

using Clock = std::chrono::steady_clock;

double ms_since(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

// Settings, pinned (printed at start so a run says what it measured).
constexpr unsigned kWidth = 640, kHeight = 480;
constexpr double kFocalPx = 800.0;
constexpr double kTagSizeM = 0.16;
constexpr double kTextureCells = 10.0, kTagCells = 8.0;  // texture: the 8-cell tag and a 1-cell white margin
constexpr double kLambda = 0.5;
constexpr double kPeriodS = 1.0 / 30.0;
constexpr unsigned char kBackground = 90;

void render(vpImageSimulator &sim, const vpHomogeneousMatrix &cMo, const vpCameraParameters &cam,
            vpImage<unsigned char> &I) {
  I = kBackground;
  sim.setCameraPosition(cMo);
  sim.getImage(I, cam);
}

// Normalized coordinates and depth of the detected corners: depth from the plane of the tag in the estimated pose
// (Z = d / (n . (x, y, 1))), so the corner order need not be known.
bool measure(vpDetectorAprilTag &detector, const vpImage<unsigned char> &I, const vpCameraParameters &cam,
             std::vector<double> &x, std::vector<double> &y, std::vector<double> &Z) {
  std::vector<vpHomogeneousMatrix> poses;
  if (!detector.detect(I, kTagSizeM, cam, poses) || detector.getNbObjects() != 1 || poses.size() != 1) {
    return false;
  }
  const vpHomogeneousMatrix &M = poses[0];
  const double nx = M[0][2], ny = M[1][2], nz = M[2][2];
  const double d = nx * M[0][3] + ny * M[1][3] + nz * M[2][3];
  std::vector<vpImagePoint> &corners = detector.getPolygon(0);
  if (corners.size() != 4) {
    return false;
  }
  x.resize(4);
  y.resize(4);
  Z.resize(4);
  for (size_t i = 0; i < 4; ++i) {
    vpPixelMeterConversion::convertPoint(cam, corners[i], x[i], y[i]);
    Z[i] = d / (nx * x[i] + ny * y[i] + nz);
  }
  return true;
}

}  // namespace

int main(int argc, char **argv) {
  if (argc < 2) {
    std::cerr << "usage: visp_reference_loop TEXTURE.pgm [ITERATIONS]" << std::endl;
    return 2;
  }
  const unsigned iterations = argc > 2 ? static_cast<unsigned>(std::atoi(argv[2])) : 600;
  try {
    vpImage<unsigned char> texture;
    vpImageIo::read(texture, argv[1]);
    const vpCameraParameters cam(kFocalPx, kFocalPx, (kWidth - 1) / 2.0, (kHeight - 1) / 2.0);
    const double half = 0.5 * kTagSizeM * kTextureCells / kTagCells;
    vpColVector X[4];
    const double corners[4][2] = {{-half, -half}, {half, -half}, {half, half}, {-half, half}};
    for (int i = 0; i < 4; ++i) {
      X[i].resize(3);
      X[i][0] = corners[i][0];
      X[i][1] = corners[i][1];
      X[i][2] = 0.0;
    }
    vpImageSimulator sim(vpImageSimulator::GRAY_SCALED);
    sim.setInterpolationType(vpImageSimulator::BILINEAR_INTERPOLATION);
    sim.init(texture, X);

    vpDetectorAprilTag detector(vpDetectorAprilTag::TAG_36h11, vpDetectorAprilTag::HOMOGRAPHY_VIRTUAL_VS);
    detector.setAprilTagQuadDecimate(1.0f);
    detector.setAprilTagNbThreads(1);

    // Desired: fronto-parallel at 50 cm; initial: 14.8 cm and 25.4 deg away (the vsp side uses the same poses).
    const vpHomogeneousMatrix cdMo(vpTranslationVector(0.0, 0.0, 0.5), vpThetaUVector(0.0, 0.0, 0.0));
    vpHomogeneousMatrix cMo(vpTranslationVector(0.07, -0.05, 0.62),
                            vpThetaUVector(vpMath::rad(12.0), vpMath::rad(-10.0), vpMath::rad(20.0)));

    std::printf("visp_reference_loop: ViSP %d.%d.%d\n", VISP_VERSION_MAJOR, VISP_VERSION_MINOR, VISP_VERSION_PATCH);
    std::printf("  image %ux%u, f = %.0f px, principal point (%.1f, %.1f)\n", kWidth, kHeight, kFocalPx,
                (kWidth - 1) / 2.0, (kHeight - 1) / 2.0);
    std::printf("  one tag36h11 of %.2f m, texture %ux%u px (tag + one white cell), vpImageSimulator bilinear\n",
                kTagSizeM, texture.getWidth(), texture.getHeight());
    std::printf("  vpDetectorAprilTag decimate 1, 1 thread, pose HOMOGRAPHY_VIRTUAL_VS\n");
    std::printf("  vpServo EYEINHAND_CAMERA, IBVS on the 4 corners, interaction CURRENT, lambda %.2f\n", kLambda);
    std::printf("  vpSimulatorCamera, period %.4f s, %u iterations from t = (0.07, -0.05, 0.62) m, "
                "tu = (12, -10, 20) deg to t = (0, 0, 0.5)\n", kPeriodS, iterations);

    vpImage<unsigned char> I(kHeight, kWidth, kBackground);
    std::vector<double> x, y, Z;
    render(sim, cdMo, cam, I);
    if (!measure(detector, I, cam, x, y, Z)) {
      std::cerr << "the desired view shows no tag" << std::endl;
      return 1;
    }
    vpServo task;
    task.setServo(vpServo::EYEINHAND_CAMERA);
    task.setInteractionMatrixType(vpServo::CURRENT);
    task.setLambda(kLambda);
    vpFeaturePoint p[4], pd[4];
    for (unsigned i = 0; i < 4; ++i) {
      pd[i].buildFrom(x[i], y[i], Z[i]);
      p[i].buildFrom(x[i], y[i], Z[i]);
      task.addFeature(p[i], pd[i]);
    }
    vpSimulatorCamera robot;
    robot.setSamplingTime(kPeriodS);
    vpHomogeneousMatrix wMc;
    robot.getPosition(wMc);
    const vpHomogeneousMatrix wMo = wMc * cMo;

    double render_ms = 0.0, detect_ms = 0.0, control_ms = 0.0, error = NAN;
    unsigned lost = 0;
    const auto t_loop = Clock::now();
    for (unsigned it = 0; it < iterations; ++it) {
      auto t0 = Clock::now();
      robot.getPosition(wMc);
      cMo = wMc.inverse() * wMo;
      render(sim, cMo, cam, I);
      render_ms += ms_since(t0);
      t0 = Clock::now();
      const bool seen = measure(detector, I, cam, x, y, Z);
      detect_ms += ms_since(t0);
      t0 = Clock::now();
      vpColVector v(6, 0.0);
      if (seen) {
        for (unsigned i = 0; i < 4; ++i) {
          p[i].buildFrom(x[i], y[i], Z[i]);
        }
        v = task.computeControlLaw();
        error = task.getError().frobeniusNorm() * kFocalPx;
      } else {
        ++lost;
      }
      robot.setVelocity(vpRobot::CAMERA_FRAME, v);
      control_ms += ms_since(t0);
    }
    const double loop_s = ms_since(t_loop) / 1e3;
    std::printf("result: {\"iterations\": %u, \"seconds\": %.6f, \"iterations_per_s\": %.3f, \"render_ms\": %.4f, "
                "\"detect_ms\": %.4f, \"control_ms\": %.4f, \"lost\": %u, \"final_error_px\": %.6f}\n",
                iterations, loop_s, iterations / loop_s, render_ms / iterations, detect_ms / iterations,
                control_ms / iterations, lost, error);
  } catch (const vpException &e) {
    std::cerr << "ViSP: " << e.getMessage() << std::endl;
    return 1;
  }
  return 0;
}

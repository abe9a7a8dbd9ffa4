#include "apriltag.hpp"

#include <cstdlib>
#include <map>
#include <stdexcept>

#include <visp3/core/vpImage.h>

namespace vsp {

vpDetectorAprilTag::vpAprilTagFamily family_from_name(const std::string &name)
{
  static const std::map<std::string, vpDetectorAprilTag::vpAprilTagFamily> families = {
      {"tag36h11", vpDetectorAprilTag::TAG_36h11},
      {"tag25h9", vpDetectorAprilTag::TAG_25h9},
      {"tag16h5", vpDetectorAprilTag::TAG_16h5},
      {"tagStandard41h12", vpDetectorAprilTag::TAG_STANDARD41h12},
      {"tagCircle21h7", vpDetectorAprilTag::TAG_CIRCLE21h7},
  };
  auto it = families.find(name);
  if (it == families.end()) {
    std::string known;
    for (const auto &kv : families) {
      known += (known.empty() ? "" : ", ") + kv.first;
    }
    throw std::invalid_argument("unknown AprilTag family '" + name + "' (known: " + known + ")");
  }
  return it->second;
}

AprilTagDetector::AprilTagDetector(const DetectorSettings &settings)
  : m_settings(settings), m_detector(family_from_name(settings.family))
{
  if (!(settings.quad_decimate >= 1.0f)) {
    throw std::invalid_argument("quad_decimate must be >= 1, got " + std::to_string(settings.quad_decimate));
  }
  if (!(settings.quad_sigma >= 0.0f)) {
    throw std::invalid_argument("quad_sigma must be >= 0, got " + std::to_string(settings.quad_sigma));
  }
  if (settings.threads < 1 || settings.threads > 64) {
    throw std::invalid_argument("threads must be in 1..64, got " + std::to_string(settings.threads));
  }
  if (!(settings.decode_sharpening >= 0.0)) {
    throw std::invalid_argument("decode_sharpening must be >= 0");
  }
  m_detector.setAprilTagQuadDecimate(settings.quad_decimate);
  m_detector.setAprilTagQuadSigma(settings.quad_sigma);
  m_detector.setAprilTagNbThreads(settings.threads);
  m_detector.setAprilTagRefineEdges(settings.refine_edges);
  m_detector.setAprilTagDecodeSharpening(settings.decode_sharpening);
}

std::vector<TagDetection> AprilTagDetector::detect(const unsigned char *pixels, unsigned int height,
                                                   unsigned int width)
{
  // vpImage wraps the caller's buffer (copyData = false): it neither copies nor frees it, and detection only reads.
  vpImage<unsigned char> image(const_cast<unsigned char *>(pixels), height, width, false);
  std::vector<TagDetection> out;
  if (!m_detector.detect(image)) {
    return out;
  }
  const std::vector<std::vector<vpImagePoint> > polygons = m_detector.getTagsCorners();
  const std::vector<int> ids = m_detector.getTagsId();
  out.reserve(ids.size());
  // The AprilTag library puts pixel centres at half-integer coordinates; ViSP's convention (and vsp's) puts them at
  // integers. Measured on rendered frames: the raw corners sit +0.5 px off the true projections on both axes.
  const double kPixelCentreOffset = 0.5;
  for (size_t i = 0; i < ids.size() && i < polygons.size(); ++i) {
    if (polygons[i].size() != 4) {
      continue;
    }
    TagDetection d;
    d.id = ids[i];
    for (int k = 0; k < 4; ++k) {
      d.corners[k][0] = polygons[i][k].get_u() - kPixelCentreOffset;
      d.corners[k][1] = polygons[i][k].get_v() - kPixelCentreOffset;
    }
    out.push_back(d);
  }
  return out;
}

} // namespace vsp

// AprilTag detection on ViSP's vpDetectorAprilTag.
#pragma once

#include <string>
#include <vector>

#include <visp3/detection/vpDetectorAprilTag.h>

namespace vsp {

struct DetectorSettings {
  std::string family = "tag36h11";
  float quad_decimate = 1.0f;
  float quad_sigma = 0.0f;
  int threads = 1;
  bool refine_edges = true;
  double decode_sharpening = 0.25;
};

struct TagDetection {
  int id;
  double corners[4][2]; // (u, v) pixels, in the order documented in vsp/_core.pyi
};

vpDetectorAprilTag::vpAprilTagFamily family_from_name(const std::string &name);

class AprilTagDetector
{
public:
  explicit AprilTagDetector(const DetectorSettings &settings);

  // Detects tags in a (height x width) 8-bit image whose rows are contiguous; the pixels are not copied.
  std::vector<TagDetection> detect(const unsigned char *pixels, unsigned int height, unsigned int width);

  const DetectorSettings &settings() const { return m_settings; }

private:
  DetectorSettings m_settings;
  vpDetectorAprilTag m_detector;
};

} // namespace vsp

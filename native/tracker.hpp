// Frame-to-frame AprilTag tracking: search a region of interest around the predicted corners first, fall back to
// a full-frame detection when a tag seen in the previous frame is not found there.
#pragma once

#include <vector>

#include "apriltag.hpp"

namespace vsp {

struct TrackerSettings {
  DetectorSettings detector;      // full-frame detection (and ROI detection, unless roi_quad_decimate says otherwise)
  bool use_roi = true;            // false: every frame is a full-frame detection
  double roi_margin = 0.3;        // margin around the predicted corners' bounding box, fraction of its larger side
  double roi_min_margin_px = 24;  // ... and at least this many pixels
  double roi_max_fraction = 0.6;  // an ROI covering more of the frame than this is searched as a full frame
  bool predict_motion = true;     // extrapolate the last corner motion (constant image velocity) for the ROI
  // Quad decimation inside the ROI: > 0 a fixed value; 0 the full-frame value; < 0 automatic, the largest integer
  // (at most 4) keeping the smallest predicted tag side at >= -roi_quad_decimate decimated pixels.
  float roi_quad_decimate = 0.0f;
  int redetect_interval = 0;      // > 0: a full-frame detection at least every this many frames (new tags)
};

enum class SearchPath { Full = 0, Roi = 1 };

struct TrackResult {
  std::vector<TagDetection> tags;
  SearchPath path = SearchPath::Full;
  bool roi_tried = false; // an ROI search failed before the full-frame one (path Full)
  PixelRect roi;          // the rectangle searched first (width 0 when none)
  float roi_quad_decimate = 0.0f;
};

class TagTrackerCore
{
public:
  explicit TagTrackerCore(const TrackerSettings &settings);

  // Tracks in a (height x width) 8-bit frame with contiguous rows (not copied; an ROI crop may be).
  TrackResult process(const unsigned char *pixels, unsigned int height, unsigned int width);

  void reset();

  const TrackerSettings &settings() const { return m_settings; }
  long frames() const { return m_frames; }
  long roi_frames() const { return m_roi_frames; }
  long fallbacks() const { return m_fallbacks; }
  // The rectangle searched first in the last frame (width 0 when the frame was searched whole straight away).
  const PixelRect &last_roi() const { return m_last_roi; }

private:
  bool predict_roi(unsigned int height, unsigned int width, PixelRect &roi, float &decimate) const;

  TrackerSettings m_settings;
  AprilTagDetector m_full;
  AprilTagDetector m_roi;
  std::vector<TagDetection> m_last;  // tags of the previous frame
  std::vector<TagDetection> m_prev;  // tags of the frame before it (motion), when consecutive
  unsigned int m_last_height = 0, m_last_width = 0;
  int m_since_full = 0;
  long m_frames = 0, m_roi_frames = 0, m_fallbacks = 0;
  PixelRect m_last_roi;
};

} // namespace vsp

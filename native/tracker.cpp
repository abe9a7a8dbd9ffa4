#include "tracker.hpp"

#include <algorithm>
#include <cmath>
#include <set>
#include <stdexcept>

namespace vsp {

namespace {

const TagDetection *find_id(const std::vector<TagDetection> &tags, int id)
{
  for (const auto &t : tags) {
    if (t.id == id) return &t;
  }
  return nullptr;
}

// Grid the ROI origin is aligned to, so that AprilTag's 4x4 threshold tiles (in decimated pixels) fall on the same
// pixels as in a full-frame detection: the ROI result then matches the full-frame one.
int alignment_for(float decimate)
{
  const int d = static_cast<int>(std::lround(decimate));
  return (std::fabs(decimate - d) < 1e-6f && d >= 1) ? 4 * d : 8;
}

} // namespace

TagTrackerCore::TagTrackerCore(const TrackerSettings &settings)
  : m_settings(settings), m_full(settings.detector), m_roi(settings.detector)
{
  if (!(settings.roi_margin >= 0.0) || !(settings.roi_margin <= 10.0)) {
    throw std::invalid_argument("roi_margin must be in [0, 10]");
  }
  if (!(settings.roi_min_margin_px >= 0.0) || !(settings.roi_min_margin_px <= 10000.0)) {
    throw std::invalid_argument("roi_min_margin_px must be in [0, 10000]");
  }
  if (!(settings.roi_max_fraction > 0.0) || !(settings.roi_max_fraction <= 1.0)) {
    throw std::invalid_argument("roi_max_fraction must be in (0, 1]");
  }
  if (!std::isfinite(settings.roi_quad_decimate) || settings.roi_quad_decimate > 64.0f ||
      (settings.roi_quad_decimate > 0.0f && settings.roi_quad_decimate < 1.0f) ||
      settings.roi_quad_decimate < -10000.0f) {
    throw std::invalid_argument("roi_quad_decimate must be 0 (same as quad_decimate), in [1, 64], or negative "
                                "(automatic, minus the smallest tag side in decimated pixels)");
  }
  if (settings.redetect_interval < 0) {
    throw std::invalid_argument("redetect_interval must be >= 0");
  }
}

void TagTrackerCore::reset()
{
  m_last.clear();
  m_prev.clear();
  m_since_full = 0;
}

bool TagTrackerCore::predict_roi(unsigned int height, unsigned int width, PixelRect &roi, float &decimate) const
{
  if (m_last.empty()) return false;
  double umin = INFINITY, vmin = INFINITY, umax = -INFINITY, vmax = -INFINITY;
  double min_side = INFINITY;
  for (const auto &t : m_last) {
    const TagDetection *before = m_settings.predict_motion ? find_id(m_prev, t.id) : nullptr;
    for (int k = 0; k < 4; ++k) {
      double u = t.corners[k][0], v = t.corners[k][1];
      umin = std::min(umin, u);
      umax = std::max(umax, u);
      vmin = std::min(vmin, v);
      vmax = std::max(vmax, v);
      if (before) {
        // Constant image velocity: the predicted corner, kept together with the last one in the box.
        const double pu = 2 * u - before->corners[k][0], pv = 2 * v - before->corners[k][1];
        umin = std::min(umin, pu);
        umax = std::max(umax, pu);
        vmin = std::min(vmin, pv);
        vmax = std::max(vmax, pv);
      }
      const int k1 = (k + 1) % 4;
      min_side = std::min(min_side, std::hypot(t.corners[k1][0] - u, t.corners[k1][1] - v));
    }
  }
  if (!std::isfinite(umin + umax + vmin + vmax)) return false;
  const double margin =
      std::max(m_settings.roi_min_margin_px, m_settings.roi_margin * std::max(umax - umin, vmax - vmin));
  decimate = m_settings.detector.quad_decimate;
  if (m_settings.roi_quad_decimate > 0) {
    decimate = m_settings.roi_quad_decimate;
  } else if (m_settings.roi_quad_decimate < 0) {
    const double wanted = -m_settings.roi_quad_decimate;
    decimate = static_cast<float>(std::max(1.0, std::min(4.0, std::floor(min_side / wanted))));
  }
  const int align = alignment_for(decimate);
  double x0 = std::floor(umin - margin), y0 = std::floor(vmin - margin);
  double x1 = std::ceil(umax + margin) + 1, y1 = std::ceil(vmax + margin) + 1;
  x0 = std::max(0.0, std::floor(x0 / align) * align);
  y0 = std::max(0.0, std::floor(y0 / align) * align);
  x1 = std::min(static_cast<double>(width), x1);
  y1 = std::min(static_cast<double>(height), y1);
  if (x1 - x0 < 16 || y1 - y0 < 16) return false;
  roi.x = static_cast<int>(x0);
  roi.y = static_cast<int>(y0);
  roi.width = static_cast<int>(x1 - x0);
  roi.height = static_cast<int>(y1 - y0);
  return true;
}

TrackResult TagTrackerCore::process(const unsigned char *pixels, unsigned int height, unsigned int width)
{
  check_frame_size(height, width); // before any state changes: a refused frame is not counted
  TrackResult result;
  ++m_frames;
  if (height != m_last_height || width != m_last_width) {
    reset();
    m_last_height = height;
    m_last_width = width;
  }
  const bool due = m_settings.redetect_interval > 0 && m_since_full + 1 >= m_settings.redetect_interval;
  PixelRect roi;
  float decimate = m_settings.detector.quad_decimate;
  if (m_settings.use_roi && !due && predict_roi(height, width, roi, decimate) &&
      static_cast<double>(roi.width) * roi.height <= m_settings.roi_max_fraction * double(width) * height) {
    m_roi.set_quad_decimate(decimate);
    result.roi = roi;
    result.roi_quad_decimate = decimate;
    result.roi_tried = true;
    std::vector<TagDetection> found = m_roi.detect_roi(pixels, height, width, roi);
    // The ROI search succeeds when it finds every tag of the previous frame.
    bool all = true;
    for (const auto &t : m_last) {
      if (!find_id(found, t.id)) {
        all = false;
        break;
      }
    }
    if (all) {
      result.tags = std::move(found);
      result.path = SearchPath::Roi;
      ++m_roi_frames;
      ++m_since_full;
    }
  }
  if (result.path != SearchPath::Roi) {
    if (result.roi_tried) ++m_fallbacks;
    result.tags = m_full.detect(pixels, height, width);
    result.path = SearchPath::Full;
    m_since_full = 0;
  }
  m_last_roi = result.roi;
  // Motion is measured between consecutive frames only.
  m_prev = std::move(m_last);
  m_last = result.tags;
  return result;
}

} // namespace vsp

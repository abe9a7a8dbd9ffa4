// Sub-pixel refinement of a tag's four corners on the full-resolution frame: each side of the black square is
// re-measured along its normal and fitted with a straight line; corners are the intersections of adjacent lines.
#pragma once

namespace vsp {

struct RefineParams {
  int iterations = 2;          // re-measure around the refined lines this many times
  int max_samples = 48;        // profiles per side
  double max_shift_px = 2.0;   // a corner that would move farther keeps its input position (when a corner is
                               // within 3 px of the frame border, clipped by the detector: 0.2 x the shorter side)
  double min_contrast = 12.0;  // grey levels between the black square and the white border
};

// `corners` (4 x (u, v), ViSP pixel convention) are refined in place. `cells` is the number of cells across the
// black square including its one-cell black border (8 for tag36h11). Returns false (corners untouched) when the
// tag is too small, too close to the image border or its edges are not measurable.
bool refine_tag_corners(const unsigned char *pixels, unsigned int height, unsigned int width, int cells,
                        double corners[4][2], const RefineParams &params = RefineParams());

} // namespace vsp

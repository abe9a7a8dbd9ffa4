// The synthetic camera's drawing: a convex polygon filled, a tag's cells drawn through a homography (nearest cell),
// every pixel decided by its own absolute coordinates alone (so a region drawn on its own equals the same region of
// a full drawing).
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

namespace vsp {

// dst: height x width pixels (row stride dst_stride bytes) whose pixel (i, j) is the image pixel (x0 + j, y0 + i).
// tex: rows x cols cells (row stride tex_stride). H: 3 x 3, row-major: image pixel (x, y, 1) -> cell (u, v, w).
//
// The rule, per pixel, in float64 with these operations in this order (no fused multiply-add):
//   w   = H6 x + (H7 y + H8)
//   a_k = (H0 - c_k H6) x + ((H1 - c_k H7) y + (H2 - c_k H8)),  c_k = k - 0.5, k = 0..cols   (u >= c_k)
//   b_k = (H3 - c_k H6) x + ((H4 - c_k H7) y + (H5 - c_k H8)),  c_k = k - 0.5, k = 0..rows   (v >= c_k)
//   cu = #{k : a_k >= 0}, cv = #{k : b_k >= 0}
//   if w > 0 and 1 <= cu <= cols and 1 <= cv <= rows: dst = tex[cv - 1][cu - 1], else dst is left as it is.
// (With w > 0, a_k >= 0 is u / w >= c_k: the cell whose centre is nearest, its edges at half-integers.)
// Each test is a monotone function of x along a row, so a row is drawn as spans: the same pixels as the rule.
// Touches no Python object (call it without the GIL).
void warp_nearest(uint8_t *dst, long height, long width, std::ptrdiff_t dst_stride, long x0, long y0,
                  const uint8_t *tex, long rows, long cols, std::ptrdiff_t tex_stride, const double H[9]);

// dst as above. vertices: n x 2 (x, y), row-major, the polygon's corners in order (either way round), convex.
// The rule, per pixel (x, y), in float64 in this order (no fused multiply-add): for each edge p -> q (q the next
// vertex, the last edge back to the first), A = p.y - q.y, B = q.x - p.x, C = p.x q.y - q.x p.y,
// e = A x + (B y + C); s = the sign of the sum of the C (twice the signed area). The pixel becomes value when
// s e >= 0 for every edge (its centre inside the polygon or on its edge); s = 0 (no area): nothing is drawn.
void fill_convex(uint8_t *dst, long height, long width, std::ptrdiff_t dst_stride, long x0, long y0,
                 const double *vertices, long n, uint8_t value);

// One layer of a supersampled drawing: a convex polygon filled (texture == nullptr) or a texture warped (as above).
struct Layer {
  const uint8_t *texture = nullptr;
  long rows = 0, cols = 0;
  std::ptrdiff_t tex_stride = 0;
  double H[9] = {0, 0, 0, 0, 0, 0, 0, 0, 0};
  const double *vertices = nullptr;  // n_vertices x 2, sample coordinates
  long n_vertices = 0;
  uint8_t value = 0;
};

// The mean of k x k samples: OpenCV's INTER_AREA rounding for a whole factor k (see render.cpp).
uint8_t box_mean(unsigned sum, int k);

// dst: height x width image pixels (row stride dst_stride), pixel (i, j) the image pixel (x0 + j, y0 + i). Each is the
// box_mean of its k x k samples, the samples (k (x0 + j) + c, k (y0 + i) + r), c, r = 0..k-1, of a drawing that
// starts as background and takes the layers in order, each by its rule above in sample coordinates: the same pixels
// as drawing the layers into a supersampled buffer and resizing it by 1/k with INTER_AREA, a row of samples at a
// time (no buffer).
void render_supersampled(uint8_t *dst, long height, long width, std::ptrdiff_t dst_stride, long x0, long y0, int k,
                         uint8_t background, const std::vector<Layer> &layers);

} // namespace vsp

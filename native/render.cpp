// The synthetic camera's texture warp (see render.hpp for the rule). Compiled with -ffp-contract=off: the rule's
// multiplications and additions are rounded one by one, as numpy rounds them.
#include "render.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <vector>

namespace vsp {

namespace {

// One test of the rule along a row: f(x) = a x + r (r = b y + c of the row) compared with 0.
struct Test {
  double a, b, c;
  double inv_a;  // 1 / a: where to start looking for a row's crossing
  int counter;  // 0: cu, 1: cv, 2: w
  bool strict;  // f > 0 (w), else f >= 0
};

inline Test make_test(double a, double b, double c, int counter, bool strict)
{
  return {a, b, c, a != 0.0 ? 1.0 / a : 0.0, counter, strict};
}

inline bool passes(double f, bool strict) { return strict ? f > 0.0 : f >= 0.0; }

// The pixels of [lo, hi) that pass the test, a span [from, to): fl(fl(a x) + r) is monotone in x (rounding is), so
// they are a suffix (a > 0), a prefix (a < 0), all or none (a == 0). Found from the real crossing -r / a, then
// moved one pixel at a time to where the rounded test changes.
inline void passing_span(double a, double inv_a, double r, bool strict, long lo, long hi, long &from, long &to)
{
  auto ok = [&](long x) { return passes(a * static_cast<double>(x) + r, strict); };
  if (a == 0.0) {
    from = lo;
    to = ok(lo) ? hi : lo;
    return;
  }
  // Where to start looking: the real crossing (only a first guess: the walk below decides, exactly).
  const double xc = std::floor(-r * inv_a);
  long x;
  if (std::isnan(xc) || xc <= static_cast<double>(lo)) {
    x = lo;
  } else if (xc >= static_cast<double>(hi - 1)) {
    x = hi - 1;
  } else {
    x = static_cast<long>(xc);
  }
  if (a > 0.0) {  // passing from some x on
    if (ok(x)) {
      while (x > lo && ok(x - 1)) --x;
    } else {
      while (x < hi && !ok(x)) ++x;
    }
    from = x;
    to = hi;
  } else {  // passing up to some x
    if (ok(x)) {
      while (x + 1 < hi && ok(x + 1)) ++x;
    } else {
      while (x >= lo && !ok(x)) --x;
    }
    from = lo;
    to = x + 1;
  }
}

struct Event {
  long x;
  int counter;
  int delta;
};

// One texture drawn through a homography (the rule of warp_nearest), row by row.
class WarpRows {
public:
  WarpRows(const uint8_t *tex, long rows, long cols, std::ptrdiff_t tex_stride, const double H[9])
      : tex_(tex), rows_(rows), cols_(cols), tex_stride_(tex_stride)
  {
    tests_.reserve(static_cast<size_t>(rows + cols + 3));
    // In the order: v (counter 1), w (counter 2), then u (counter 0): a row where v is outside the texture
    // everywhere (every v test passes nowhere, or everywhere) or w passes nowhere draws nothing, whatever u.
    for (long k = 0; k <= rows; ++k) {
      const double ck = static_cast<double>(k) - 0.5;
      tests_.push_back(make_test(H[3] - ck * H[6], H[4] - ck * H[7], H[5] - ck * H[8], 1, false));
    }
    tests_.push_back(make_test(H[6], H[7], H[8], 2, true));
    for (long k = 0; k <= cols; ++k) {
      const double ck = static_cast<double>(k) - 0.5;
      tests_.push_back(make_test(H[0] - ck * H[6], H[1] - ck * H[7], H[2] - ck * H[8], 0, false));
    }
    events_.reserve(2 * tests_.size());
  }

  // Draw image row y, pixels [lo, hi), into row (row[0] is pixel lo).
  void draw(uint8_t *row, long y_abs, long lo, long hi)
  {
    if (rows_ <= 0 || cols_ <= 0 || hi <= lo) return;
    const double y = static_cast<double>(y_abs);
    const size_t n_vw = static_cast<size_t>(rows_ + 2);
    int count[3] = {0, 0, 0};  // tests passed at the current pixel
    events_.clear();
    long v_none = 0, v_all = 0;
    bool w_none = false;
    for (size_t j = 0; j < tests_.size(); ++j) {
      const Test &t = tests_[j];
      long from, to;
      passing_span(t.a, t.inv_a, t.b * y + t.c, t.strict, lo, hi, from, to);
      if (t.counter == 1) {
        v_none += from >= to;
        v_all += from == lo && to == hi;
      } else if (t.counter == 2) {
        w_none = from >= to;
      }
      if (j + 1 == n_vw && (w_none || v_none == rows_ + 1 || v_all == rows_ + 1)) return;
      if (from >= to) continue;
      if (from == lo) {
        ++count[t.counter];
      } else {
        events_.push_back({from, t.counter, +1});
      }
      if (to < hi) events_.push_back({to, t.counter, -1});
    }
    for (size_t j = 1; j < events_.size(); ++j) {  // insertion sort: a few dozen events
      const Event e = events_[j];
      size_t k = j;
      for (; k > 0 && events_[k - 1].x > e.x; --k) events_[k] = events_[k - 1];
      events_[k] = e;
    }
    long x = lo;
    size_t e = 0;
    while (x < hi) {
      while (e < events_.size() && events_[e].x == x) {
        count[events_[e].counter] += events_[e].delta;
        ++e;
      }
      const long next = e < events_.size() ? events_[e].x : hi;
      if (count[2] == 1 && count[0] >= 1 && count[0] <= cols_ && count[1] >= 1 && count[1] <= rows_) {
        const uint8_t value = tex_[(count[1] - 1) * tex_stride_ + (count[0] - 1)];
        std::memset(row + (x - lo), value, static_cast<size_t>(next - x));
      }
      x = next;
    }
  }

private:
  const uint8_t *tex_;
  long rows_, cols_;
  std::ptrdiff_t tex_stride_;
  std::vector<Test> tests_;
  std::vector<Event> events_;
};

// One convex polygon filled (the rule of fill_convex), row by row.
class FillRows {
public:
  FillRows(const double *vertices, long n, uint8_t value) : value_(value)
  {
    if (n < 3) return;
    edges_.reserve(static_cast<size_t>(n));
    double area2 = 0.0;
    for (long i = 0; i < n; ++i) {
      const double *p = vertices + 2 * i;
      const double *q = vertices + 2 * ((i + 1) % n);
      const double C = p[0] * q[1] - q[0] * p[1];
      edges_.push_back(make_test(p[1] - q[1], q[0] - p[0], C, 0, false));
      area2 += C;
    }
    if (!(area2 != 0.0)) {  // no area (or not a number): nothing drawn
      edges_.clear();
      return;
    }
    if (area2 < 0.0) {
      // s e = (s A) x + ((s B) y + (s C)): negating every coefficient negates e exactly (rounding is symmetric).
      for (Test &e : edges_) {
        e.a = -e.a;
        e.b = -e.b;
        e.c = -e.c;
        e.inv_a = -e.inv_a;
      }
    }
  }

  void draw(uint8_t *row, long y_abs, long lo, long hi) const
  {
    if (edges_.empty() || hi <= lo) return;
    const double y = static_cast<double>(y_abs);
    long from = lo, to = hi;
    for (const Test &e : edges_) {
      long f, t;
      passing_span(e.a, e.inv_a, e.b * y + e.c, false, lo, hi, f, t);
      from = std::max(from, f);
      to = std::min(to, t);
      if (from >= to) return;
    }
    std::memset(row + (from - lo), value_, static_cast<size_t>(to - from));
  }

private:
  uint8_t value_;
  std::vector<Test> edges_;
};

} // namespace

void warp_nearest(uint8_t *dst, long height, long width, std::ptrdiff_t dst_stride, long x0, long y0,
                  const uint8_t *tex, long rows, long cols, std::ptrdiff_t tex_stride, const double H[9])
{
  if (height <= 0 || width <= 0) return;
  WarpRows warp(tex, rows, cols, tex_stride, H);
  for (long i = 0; i < height; ++i) warp.draw(dst + i * dst_stride, y0 + i, x0, x0 + width);
}

void fill_convex(uint8_t *dst, long height, long width, std::ptrdiff_t dst_stride, long x0, long y0,
                 const double *vertices, long n, uint8_t value)
{
  if (height <= 0 || width <= 0) return;
  FillRows fill(vertices, n, value);
  for (long i = 0; i < height; ++i) fill.draw(dst + i * dst_stride, y0 + i, x0, x0 + width);
}

uint8_t box_mean(unsigned sum, int k)
{
  // As OpenCV's INTER_AREA resize by a whole factor k rounds (cv::resize, tested against it): k = 2 rounds halves
  // up; every other k rounds sum * (1 / k^2), in float, to the nearest (halves to even).
  if (k == 2) return static_cast<uint8_t>((sum + 2) >> 2);
  const float scale = 1.0f / static_cast<float>(k * k);
  const long v = std::lrint(static_cast<float>(sum) * scale);
  return static_cast<uint8_t>(v < 0 ? 0 : (v > 255 ? 255 : v));
}

void render_supersampled(uint8_t *dst, long height, long width, std::ptrdiff_t dst_stride, long x0, long y0, int k,
                         uint8_t background, const std::vector<Layer> &layers)
{
  if (height <= 0 || width <= 0 || k < 1) return;
  std::vector<FillRows> fills;
  std::vector<WarpRows> warps;
  fills.reserve(layers.size());
  warps.reserve(layers.size());
  for (const Layer &l : layers) {
    if (l.texture != nullptr) {
      warps.emplace_back(l.texture, l.rows, l.cols, l.tex_stride, l.H);
    } else {
      fills.emplace_back(l.vertices, l.n_vertices, l.value);
    }
  }
  const long lo = k * x0, hi = k * (x0 + width);
  const size_t n_samples = static_cast<size_t>(hi - lo);
  // k = 1, 2: the k rows of samples kept and averaged at once; larger k: summed column by column as drawn.
  const int kept = k <= 2 ? k : 1;
  std::vector<uint8_t> samples(n_samples * static_cast<size_t>(kept));
  std::vector<uint16_t> column_sums(k > 2 && k <= 16 ? n_samples : 0);  // k^2 255 < 2^16 for k <= 16
  std::vector<unsigned> wide_sums(k > 16 ? n_samples : 0);
  auto draw_row = [&](uint8_t *out, long ys) {
    std::memset(out, background, n_samples);
    size_t f = 0, w = 0;
    for (const Layer &l : layers) {
      if (l.texture != nullptr) {
        warps[w++].draw(out, ys, lo, hi);
      } else {
        fills[f++].draw(out, ys, lo, hi);
      }
    }
  };
  for (long i = 0; i < height; ++i) {
    uint8_t *row = dst + i * dst_stride;
    if (k == 1) {
      draw_row(row, y0 + i);  // one sample a pixel: the samples are the pixels
      continue;
    }
    if (k == 2) {
      uint8_t *a = samples.data();
      uint8_t *b = a + n_samples;
      draw_row(a, 2 * (y0 + i));
      draw_row(b, 2 * (y0 + i) + 1);
      for (long j = 0; j < width; ++j) {
        const unsigned sum = static_cast<unsigned>(a[2 * j]) + a[2 * j + 1] + b[2 * j] + b[2 * j + 1];
        row[j] = static_cast<uint8_t>((sum + 2u) >> 2);
      }
      continue;
    }
    for (int r = 0; r < k; ++r) {
      uint8_t *sr = samples.data();
      draw_row(sr, k * (y0 + i) + r);
      if (k <= 16) {
        uint16_t *c = column_sums.data();
        if (r == 0) {
          for (size_t x = 0; x < n_samples; ++x) c[x] = sr[x];
        } else {
          for (size_t x = 0; x < n_samples; ++x) c[x] = static_cast<uint16_t>(c[x] + sr[x]);
        }
      } else {
        unsigned *c = wide_sums.data();
        for (size_t x = 0; x < n_samples; ++x) c[x] = (r == 0 ? 0u : c[x]) + sr[x];
      }
    }
    for (long j = 0; j < width; ++j) {
      unsigned acc = 0;
      if (k <= 16) {
        for (int q = 0; q < k; ++q) acc += column_sums[static_cast<size_t>(k * j + q)];
      } else {
        for (int q = 0; q < k; ++q) acc += wide_sums[static_cast<size_t>(k * j + q)];
      }
      row[j] = box_mean(acc, k);
    }
  }
}

} // namespace vsp

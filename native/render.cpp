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

} // namespace

void warp_nearest(uint8_t *dst, long height, long width, std::ptrdiff_t dst_stride, long x0, long y0,
                  const uint8_t *tex, long rows, long cols, std::ptrdiff_t tex_stride, const double H[9])
{
  if (height <= 0 || width <= 0 || rows <= 0 || cols <= 0) return;
  std::vector<Test> tests;
  tests.reserve(static_cast<size_t>(rows + cols + 3));
  for (long k = 0; k <= cols; ++k) {
    const double ck = static_cast<double>(k) - 0.5;
    tests.push_back(make_test(H[0] - ck * H[6], H[1] - ck * H[7], H[2] - ck * H[8], 0, false));
  }
  for (long k = 0; k <= rows; ++k) {
    const double ck = static_cast<double>(k) - 0.5;
    tests.push_back(make_test(H[3] - ck * H[6], H[4] - ck * H[7], H[5] - ck * H[8], 1, false));
  }
  tests.push_back(make_test(H[6], H[7], H[8], 2, true));
  std::vector<Event> events;
  events.reserve(2 * tests.size());
  const long lo = x0, hi = x0 + width;
  // The row tests in the order: v (counter 1), w (counter 2), then u (counter 0): a row where v is outside the
  // texture everywhere (every v test passes nowhere, or everywhere) or w passes nowhere draws nothing, whatever u.
  std::stable_partition(tests.begin(), tests.end(), [](const Test &t) { return t.counter != 0; });
  const size_t n_vw = static_cast<size_t>(rows + 2);
  for (long i = 0; i < height; ++i) {
    const double y = static_cast<double>(y0 + i);
    int count[3] = {0, 0, 0};  // tests passed at the current pixel
    events.clear();
    int v_none = 0, v_all = 0;
    bool skip = false;
    for (size_t j = 0; j < tests.size(); ++j) {
      const Test &t = tests[j];
      const double r = t.b * y + t.c;
      long from, to;
      passing_span(t.a, t.inv_a, r, t.strict, lo, hi, from, to);
      if (t.counter == 1) {
        v_none += from >= to;
        v_all += from == lo && to == hi;
      } else if (t.counter == 2 && from >= to) {
        skip = true;
      }
      if (j + 1 == n_vw && (skip || v_none == rows + 1 || v_all == rows + 1)) {
        skip = true;
        break;
      }
      if (from >= to) continue;
      if (from == lo) {
        ++count[t.counter];
      } else {
        events.push_back({from, t.counter, +1});
      }
      if (to < hi) events.push_back({to, t.counter, -1});
    }
    if (skip) continue;
    for (size_t j = 1; j < events.size(); ++j) {  // insertion sort: a few dozen events
      const Event e = events[j];
      size_t k = j;
      for (; k > 0 && events[k - 1].x > e.x; --k) events[k] = events[k - 1];
      events[k] = e;
    }
    uint8_t *row = dst + i * dst_stride;
    long x = lo;
    size_t e = 0;
    while (x < hi) {
      while (e < events.size() && events[e].x == x) {
        count[events[e].counter] += events[e].delta;
        ++e;
      }
      const long next = e < events.size() ? events[e].x : hi;
      if (count[2] == 1 && count[0] >= 1 && count[0] <= cols && count[1] >= 1 && count[1] <= rows) {
        const uint8_t value = tex[(count[1] - 1) * tex_stride + (count[0] - 1)];
        std::memset(row + (x - lo), value, static_cast<size_t>(next - x));
      }
      x = next;
    }
  }
}

void fill_convex(uint8_t *dst, long height, long width, std::ptrdiff_t dst_stride, long x0, long y0,
                 const double *vertices, long n, uint8_t value)
{
  if (height <= 0 || width <= 0 || n < 3) return;
  std::vector<Test> edges;
  edges.reserve(static_cast<size_t>(n));
  double area2 = 0.0;
  for (long i = 0; i < n; ++i) {
    const double *p = vertices + 2 * i;
    const double *q = vertices + 2 * ((i + 1) % n);
    const double C = p[0] * q[1] - q[0] * p[1];
    edges.push_back(make_test(p[1] - q[1], q[0] - p[0], C, 0, false));
    area2 += C;
  }
  if (!(area2 != 0.0)) return;  // no area (or not a number): nothing drawn
  if (area2 < 0.0) {
    for (Test &e : edges) {
      e.a = -e.a;
      e.b = -e.b;
      e.c = -e.c;
      e.inv_a = -e.inv_a;
    }
  }
  // s e = (s A) x + ((s B) y + (s C)): negating every coefficient negates e exactly (rounding is symmetric).
  const long lo = x0, hi = x0 + width;
  for (long i = 0; i < height; ++i) {
    const double y = static_cast<double>(y0 + i);
    long from = lo, to = hi;
    for (const Test &e : edges) {
      long f, t;
      passing_span(e.a, e.inv_a, e.b * y + e.c, false, lo, hi, f, t);
      from = std::max(from, f);
      to = std::min(to, t);
      if (from >= to) break;
    }
    if (from < to) std::memset(dst + i * dst_stride + (from - lo), value, static_cast<size_t>(to - from));
  }
}

} // namespace vsp

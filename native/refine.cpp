#include "refine.hpp"

#include <algorithm>
#include <cmath>
#include <vector>

namespace vsp {

namespace {

struct Vec2 {
  double x, y;
};

inline Vec2 operator+(Vec2 a, Vec2 b) { return {a.x + b.x, a.y + b.y}; }
inline Vec2 operator-(Vec2 a, Vec2 b) { return {a.x - b.x, a.y - b.y}; }
inline Vec2 operator*(double s, Vec2 a) { return {s * a.x, s * a.y}; }
inline double dot(Vec2 a, Vec2 b) { return a.x * b.x + a.y * b.y; }
inline double norm(Vec2 a) { return std::sqrt(dot(a, a)); }

// Bilinear interpolation, pixel centres at integer (u, v). The caller keeps (u, v) inside [0, w-1] x [0, h-1].
inline double bilinear(const unsigned char *img, unsigned int w, double u, double v)
{
  const int iu = static_cast<int>(u), iv = static_cast<int>(v);
  const double fu = u - iu, fv = v - iv;
  const unsigned char *p = img + static_cast<size_t>(iv) * w + iu;
  const double top = p[0] + fu * (p[1] - p[0]);
  const double bot = p[w] + fu * (p[w + 1] - p[w]);
  return top + fv * (bot - top);
}

// A line n . x = c with |n| = 1.
struct Line {
  Vec2 n;
  double c;
};

double median(std::vector<double> v)
{
  if (v.empty()) return 0.0;
  auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

// Total least-squares line through points (one pass of outlier rejection at 3 robust sigmas).
bool fit_line(const std::vector<Vec2> &pts, Line &line)
{
  std::vector<char> keep(pts.size(), 1);
  for (int pass = 0; pass < 2; ++pass) {
    double n = 0, mx = 0, my = 0;
    for (size_t i = 0; i < pts.size(); ++i) {
      if (keep[i]) {
        mx += pts[i].x;
        my += pts[i].y;
        n += 1;
      }
    }
    if (n < 4) return false;
    mx /= n;
    my /= n;
    double sxx = 0, sxy = 0, syy = 0;
    for (size_t i = 0; i < pts.size(); ++i) {
      if (keep[i]) {
        const double dx = pts[i].x - mx, dy = pts[i].y - my;
        sxx += dx * dx;
        sxy += dx * dy;
        syy += dy * dy;
      }
    }
    // Normal = eigenvector of the scatter matrix with the smaller eigenvalue.
    const double theta = 0.5 * std::atan2(2 * sxy, sxx - syy); // direction of the larger one
    line.n = {-std::sin(theta), std::cos(theta)};
    line.c = line.n.x * mx + line.n.y * my;
    if (pass == 1) break;
    std::vector<double> res;
    res.reserve(pts.size());
    for (const auto &p : pts) res.push_back(std::fabs(dot(line.n, p) - line.c));
    const double sigma = std::max(1.4826 * median(res), 0.02);
    for (size_t i = 0; i < pts.size(); ++i) keep[i] = res[i] <= 3.0 * sigma;
  }
  return true;
}

bool intersect(const Line &a, const Line &b, Vec2 &p)
{
  const double det = a.n.x * b.n.y - a.n.y * b.n.x;
  if (std::fabs(det) < 1e-6) return false;
  p = {(a.c * b.n.y - a.n.y * b.c) / det, (a.n.x * b.c - a.c * b.n.x) / det};
  return true;
}

} // namespace

bool refine_tag_corners(const unsigned char *pixels, unsigned int height, unsigned int width, int cells,
                        double corners[4][2], const RefineParams &params)
{
  if (cells < 3 || width < 8 || height < 8) return false;
  Vec2 c[4], input[4];
  for (int k = 0; k < 4; ++k) {
    c[k] = {corners[k][0], corners[k][1]};
    input[k] = c[k];
    if (!std::isfinite(c[k].x) || !std::isfinite(c[k].y)) return false;
    // Corners far off the frame (the geometry below would overflow): nothing to refine.
    if (std::fabs(c[k].x) > 4.0 * width + 1e4 || std::fabs(c[k].y) > 4.0 * height + 1e4) return false;
  }
  const double umax = width - 1.001, vmax = height - 1.001;
  bool clipped = false;
  for (int k = 0; k < 4; ++k) {
    clipped |= std::min(std::min(c[k].x, c[k].y), std::min(width - 1 - c[k].x, height - 1 - c[k].y)) < 3.0;
  }
  const double dt = 0.25; // profile step along the normal, px

  for (int iter = 0; iter < params.iterations; ++iter) {
    const Vec2 centre = 0.25 * (c[0] + c[1] + c[2] + c[3]);
    Line lines[4];
    for (int e = 0; e < 4; ++e) {
      const Vec2 a = c[e], b = c[(e + 1) % 4];
      const double len = norm(b - a);
      if (len < 8.0) return false;
      const Vec2 d = (1.0 / len) * (b - a);
      Vec2 n = {-d.y, d.x};
      if (dot(n, a - centre) < 0) n = -1.0 * n; // outward: from the black square to its white border
      // Width of the black border across this side: the quad's extent along n over the number of cells.
      const Vec2 o1 = c[(e + 2) % 4], o2 = c[(e + 3) % 4];
      const double extent = std::min(dot(n, a - o1), dot(n, a - o2));
      const double cell = extent / cells;
      // Half-width of the profile: stays inside the black border cell inwards and inside the white border outwards.
      const double half = std::min(3.0, 0.75 * cell);
      if (half < 1.5) return false;
      const int nt = static_cast<int>(std::floor(half / dt));
      const double margin = std::max(2.0, 0.6 * cell); // keep away from the corners (the other side bends in)
      const double usable = len - 2 * margin;
      if (usable < 4.0) return false;
      const int ns = std::max(4, std::min(params.max_samples, static_cast<int>(usable)));
      std::vector<std::vector<double> > profiles;
      std::vector<Vec2> bases;
      profiles.reserve(ns);
      bases.reserve(ns);
      std::vector<double> dark, bright;
      for (int s = 0; s < ns; ++s) {
        const Vec2 base = a + (margin + usable * (s + 0.5) / ns) * d;
        const Vec2 lo = base + (-nt * dt) * n, hi = base + (nt * dt) * n;
        // Written so that a NaN also fails: bilinear() must only see points on the frame.
        if (!(std::min(lo.x, hi.x) >= 0 && std::min(lo.y, hi.y) >= 0 && std::max(lo.x, hi.x) <= umax &&
              std::max(lo.y, hi.y) <= vmax)) {
          continue;
        }
        std::vector<double> f(2 * nt + 1);
        for (int j = -nt; j <= nt; ++j) {
          const Vec2 q = base + (j * dt) * n;
          f[j + nt] = bilinear(pixels, width, q.x, q.y);
        }
        dark.push_back((f[0] + f[1] + f[2]) / 3.0);
        bright.push_back((f[2 * nt] + f[2 * nt - 1] + f[2 * nt - 2]) / 3.0);
        profiles.push_back(std::move(f));
        bases.push_back(base);
      }
      if (profiles.size() < 4) return false;
      // Levels pooled over the side: less noisy than per profile.
      const double lo_level = median(dark), hi_level = median(bright);
      const double contrast = hi_level - lo_level;
      if (contrast < params.min_contrast) return false;
      // Edge position along each profile by the area method: the integral of the normalised darkness from -half
      // to +half equals the distance from -half to the step, whatever the (unit-area) blur of the step.
      std::vector<Vec2> pts;
      pts.reserve(profiles.size());
      for (size_t s = 0; s < profiles.size(); ++s) {
        const auto &f = profiles[s];
        double area = 0.0;
        for (int j = 0; j < 2 * nt + 1; ++j) {
          const double darkness = (hi_level - f[j]) / contrast;
          area += (j == 0 || j == 2 * nt) ? 0.5 * darkness : darkness;
        }
        area *= dt;
        const double t = area - nt * dt;
        if (std::fabs(t) > half) continue;
        pts.push_back(bases[s] + t * n);
      }
      if (!fit_line(pts, lines[e])) return false;
    }
    Vec2 next[4];
    for (int k = 0; k < 4; ++k) {
      if (!intersect(lines[(k + 3) % 4], lines[k], next[k])) return false;
      // A tag running off the frame is clipped by the detector at the border (which drags its other corners too);
      // the lines fitted on its visible parts put the corners where they really are, possibly farther away.
      double allowed = params.max_shift_px;
      if (clipped) {
        const double side = std::min(norm(c[(k + 1) % 4] - c[k]), norm(c[(k + 3) % 4] - c[k]));
        allowed = std::max(allowed, 0.2 * side);
      }
      if (norm(next[k] - input[k]) > allowed) return false;
    }
    for (int k = 0; k < 4; ++k) c[k] = next[k];
  }
  for (int k = 0; k < 4; ++k) {
    corners[k][0] = c[k].x;
    corners[k][1] = c[k].y;
  }
  return true;
}

} // namespace vsp

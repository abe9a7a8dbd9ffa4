#include "homography.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <stdexcept>
#include <string>

#include "numeric_guard.hpp"
#include "visp_compat.hpp"

#include <visp3/core/vpColVector.h>
#include <visp3/core/vpMatrix.h>

namespace vsp {

namespace {

// Singular value decomposition M = U diag(w) V^T with the singular values sorted in decreasing order.
void sorted_svd(const vpMatrix &M, vpMatrix &U, vpColVector &w, vpMatrix &V)
{
  U = M;
  vpColVector w0;
  vpMatrix V0;
  U.svd(w0, V0);
  const unsigned int k = w0.getRows();
  std::vector<unsigned int> order(k);
  for (unsigned int i = 0; i < k; ++i) order[i] = i;
  std::sort(order.begin(), order.end(), [&](unsigned int a, unsigned int b) { return w0[a] > w0[b]; });
  vpMatrix U1(U.getRows(), k), V1(V0.getRows(), k);
  w.resize(k);
  for (unsigned int j = 0; j < k; ++j) {
    w[j] = w0[order[j]];
    for (unsigned int i = 0; i < U.getRows(); ++i) U1[i][j] = U[i][order[j]];
    for (unsigned int i = 0; i < V0.getRows(); ++i) V1[i][j] = V0[i][order[j]];
  }
  U = U1;
  V = V1;
}

// Hartley normalisation: T maps the points to centroid 0, mean distance sqrt(2). Throws when they coincide.
Mat3 normalising_transform(const double *pts, size_t n, const char *which)
{
  double mx = 0, my = 0;
  for (size_t i = 0; i < n; ++i) {
    mx += pts[2 * i];
    my += pts[2 * i + 1];
  }
  mx /= n;
  my /= n;
  double dist = 0, sxx = 0, sxy = 0, syy = 0;
  for (size_t i = 0; i < n; ++i) {
    const double dx = pts[2 * i] - mx, dy = pts[2 * i + 1] - my;
    dist += std::sqrt(dx * dx + dy * dy);
    sxx += dx * dx;
    sxy += dx * dy;
    syy += dy * dy;
  }
  dist /= n;
  const double scale_ref = std::max({std::fabs(mx), std::fabs(my), dist, 1.0});
  if (!(dist > 1e-12 * scale_ref)) {
    throw std::invalid_argument(std::string(which) + ": the points coincide; a homography needs 4 points in "
                                                     "general position");
  }
  // Collinearity: the smaller principal spread is negligible against the larger one.
  const double tr = sxx + syy, det = sxx * syy - sxy * sxy;
  const double disc = std::sqrt(std::max(0.0, tr * tr / 4 - det));
  const double l1 = tr / 2 + disc, l2 = std::max(0.0, tr / 2 - disc);
  if (std::sqrt(l2) < 1e-9 * std::sqrt(l1)) {
    throw std::invalid_argument(std::string(which) + ": the points are collinear; a homography needs 4 points in "
                                                     "general position");
  }
  const double s = std::sqrt(2.0) / dist;
  return {s, 0, -s * mx, 0, s, -s * my, 0, 0, 1};
}

Mat3 mul(const Mat3 &A, const Mat3 &B)
{
  Mat3 C{};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      for (int k = 0; k < 3; ++k) C[3 * i + j] += A[3 * i + k] * B[3 * k + j];
  return C;
}

Mat3 inverse_similarity(const Mat3 &T)
{
  // T = [s 0 a; 0 s b; 0 0 1]
  const double s = T[0];
  return {1 / s, 0, -T[2] / s, 0, 1 / s, -T[5] / s, 0, 0, 1};
}

Vec3 mat_vec(const Mat3 &M, const Vec3 &v)
{
  return {M[0] * v[0] + M[1] * v[1] + M[2] * v[2], M[3] * v[0] + M[4] * v[1] + M[5] * v[2],
          M[6] * v[0] + M[7] * v[1] + M[8] * v[2]};
}

Vec3 cross(const Vec3 &a, const Vec3 &b)
{
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}

double dot3(const Vec3 &a, const Vec3 &b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

Vec3 normalized(const Vec3 &a)
{
  const double n = std::sqrt(dot3(a, a));
  return {a[0] / n, a[1] / n, a[2] / n};
}

Mat3 dlt_core(const double *p_star, const double *p, const std::vector<size_t> &idx)
{
  const size_t n = idx.size();
  std::vector<double> a(2 * n), b(2 * n);
  for (size_t i = 0; i < n; ++i) {
    a[2 * i] = p_star[2 * idx[i]];
    a[2 * i + 1] = p_star[2 * idx[i] + 1];
    b[2 * i] = p[2 * idx[i]];
    b[2 * i + 1] = p[2 * idx[i] + 1];
  }
  const Mat3 Ta = normalising_transform(a.data(), n, "p_star");
  const Mat3 Tb = normalising_transform(b.data(), n, "p");
  const unsigned int rows = static_cast<unsigned int>(std::max<size_t>(2 * n, 9));
  vpMatrix A(rows, 9, 0.0);
  for (size_t i = 0; i < n; ++i) {
    const double x = Ta[0] * a[2 * i] + Ta[2], y = Ta[4] * a[2 * i + 1] + Ta[5];
    const double u = Tb[0] * b[2 * i] + Tb[2], v = Tb[4] * b[2 * i + 1] + Tb[5];
    // p x (G p*) = 0, two independent rows.
    double *r0 = A[static_cast<unsigned int>(2 * i)];
    double *r1 = A[static_cast<unsigned int>(2 * i + 1)];
    r0[3] = -x; r0[4] = -y; r0[5] = -1; r0[6] = v * x; r0[7] = v * y; r0[8] = v;
    r1[0] = x;  r1[1] = y;  r1[2] = 1;  r1[6] = -u * x; r1[7] = -u * y; r1[8] = -u;
  }
  vpMatrix U, V;
  vpColVector w;
  sorted_svd(A, U, w, V);
  // A unique solution needs rank 8: the second smallest singular value must not vanish.
  if (!(w[7] > 1e-9 * w[0])) {
    throw std::invalid_argument("degenerate correspondences (three or more of the points collinear, or repeated "
                                "points): the homography is not determined");
  }
  Mat3 Gn;
  for (int k = 0; k < 9; ++k) Gn[k] = V[k][8];
  // A homography is invertible; a singular fit means points collinear in one image but not in the other.
  {
    vpMatrix Gm(3, 3), Ug, Vg;
    vpColVector wg;
    for (int k = 0; k < 9; ++k) Gm[k / 3][k % 3] = Gn[k];
    sorted_svd(Gm, Ug, wg, Vg);
    if (!(wg[2] > 1e-8 * wg[0])) {
      throw std::invalid_argument("degenerate correspondences (points collinear in one image and not in the "
                                  "other): no invertible homography maps them");
    }
  }
  Mat3 G = mul(inverse_similarity(Tb), mul(Gn, Ta));
  // Scale: unit Frobenius norm, G[8] >= 0 when it is not ~0.
  double f = 0;
  for (double g : G) f += g * g;
  f = std::sqrt(f);
  if (G[8] < 0) f = -f;
  for (double &g : G) g /= f;
  return G;
}

// The rotation closest to U diag(w) V^T (Frobenius norm): U diag(1, 1, det(U V^T)) V^T, a proper rotation even
// when U V^T is a reflection (e.g. a mirrored view: det H < 0).
vpMatrix closest_rotation(const vpMatrix &U, const vpMatrix &V)
{
  vpMatrix UVt = U * V.t();
  const double det = UVt.det();
  if (det >= 0) return UVt;
  vpMatrix D(3, 3);
  D.eye();
  D[2][2] = -1.0;  // the smallest singular value's direction is flipped (U and V are sorted, decreasing)
  return U * D * V.t();
}

// Twice the signed area of the triangle (a, b, c).
double area2(const double *pts, size_t a, size_t b, size_t c)
{
  return (pts[2 * b] - pts[2 * a]) * (pts[2 * c + 1] - pts[2 * a + 1]) -
         (pts[2 * b + 1] - pts[2 * a + 1]) * (pts[2 * c] - pts[2 * a]);
}

bool sample_degenerate(const double *pts, const size_t s[4])
{
  double scale = 0;
  for (int i = 0; i < 4; ++i)
    for (int j = i + 1; j < 4; ++j)
      scale = std::max(scale, std::hypot(pts[2 * s[i]] - pts[2 * s[j]], pts[2 * s[i] + 1] - pts[2 * s[j] + 1]));
  if (!(scale > 0)) return true;
  const double eps = 1e-3 * scale * scale;
  const int tri[4][3] = {{0, 1, 2}, {0, 1, 3}, {0, 2, 3}, {1, 2, 3}};
  for (const auto &t : tri) {
    if (std::fabs(area2(pts, s[t[0]], s[t[1]], s[t[2]])) < eps) return true;
  }
  return false;
}

} // namespace

Mat3 homography_dlt(const double *p_star, const double *p, size_t n)
{
  if (n < 4) {
    throw std::invalid_argument("a homography needs at least 4 correspondences, got " + std::to_string(n));
  }
  std::vector<size_t> idx(n);
  for (size_t i = 0; i < n; ++i) idx[i] = i;
  return dlt_core(p_star, p, idx);
}

std::vector<double> transfer_errors(const Mat3 &G, const double *p_star, const double *p, size_t n)
{
  std::vector<double> e(n);
  for (size_t i = 0; i < n; ++i) {
    const Vec3 q = mat_vec(G, {p_star[2 * i], p_star[2 * i + 1], 1.0});
    if (!(std::fabs(q[2]) > 1e-300)) {
      e[i] = std::numeric_limits<double>::infinity();
      continue;
    }
    e[i] = std::hypot(q[0] / q[2] - p[2 * i], q[1] / q[2] - p[2 * i + 1]);
    if (!std::isfinite(e[i])) e[i] = std::numeric_limits<double>::infinity();
  }
  return e;
}

RobustHomography homography_ransac(const double *p_star, const double *p, size_t n, const RansacParams &params)
{
  if (n < 4) {
    throw std::invalid_argument("a homography needs at least 4 correspondences, got " + std::to_string(n));
  }
  if (!(params.threshold > 0) || !std::isfinite(params.threshold)) {
    throw std::invalid_argument("ransac threshold must be > 0");
  }
  if (params.max_iterations < 1) throw std::invalid_argument("ransac max_iterations must be >= 1");
  if (!(params.confidence > 0 && params.confidence < 1)) {
    throw std::invalid_argument("ransac confidence must be in (0, 1)");
  }
  // The whole set must not be degenerate (gives the caller a clear error instead of "no consensus").
  {
    normalising_transform(p_star, n, "p_star");
    normalising_transform(p, n, "p");
  }
  std::mt19937_64 rng(params.seed);
  const double thr = params.threshold;
  size_t best_count = 0;
  double best_cost = INFINITY;
  std::vector<uint8_t> best(n, 0);
  long needed = params.max_iterations;
  int it = 0;
  std::vector<size_t> sample(4);
  for (; it < needed && it < params.max_iterations; ++it) {
    size_t s[4];
    for (int k = 0; k < 4; ++k) {
      bool again;
      do {
        s[k] = static_cast<size_t>(rng() % n);
        again = false;
        for (int j = 0; j < k; ++j) again |= (s[j] == s[k]);
      } while (again);
    }
    if (sample_degenerate(p_star, s) || sample_degenerate(p, s)) continue;
    for (int k = 0; k < 4; ++k) sample[k] = s[k];
    Mat3 G;
    try {
      G = dlt_core(p_star, p, sample);
    } catch (const std::invalid_argument &) {
      continue;
    }
    const std::vector<double> e = transfer_errors(G, p_star, p, n);
    size_t count = 0;
    double cost = 0;
    for (size_t i = 0; i < n; ++i) {
      // MSAC-like cost: truncated squared error breaks ties between consensus sets of equal size.
      const double e2 = std::min(e[i] * e[i], thr * thr);
      cost += e2;
      count += e[i] < thr;
    }
    if (count > best_count || (count == best_count && cost < best_cost)) {
      best_count = count;
      best_cost = cost;
      for (size_t i = 0; i < n; ++i) best[i] = e[i] < thr;
      const double w = static_cast<double>(count) / n;
      const double w4 = w * w * w * w;
      if (w4 >= 1.0 - 1e-12) {
        needed = it + 1;
      } else if (w4 > 0) {
        needed = static_cast<long>(std::ceil(std::log(1 - params.confidence) / std::log(1 - w4)));
      }
    }
  }
  // A 4-point sample always explains itself: with more points, a consensus must include at least one more.
  const size_t min_consensus = std::min<size_t>(n, 5);
  if (best_count < min_consensus) {
    throw std::runtime_error("RANSAC found no consensus of " + std::to_string(min_consensus) +
                             " correspondences within threshold " + std::to_string(thr));
  }
  RobustHomography out;
  out.iterations = it;
  out.inliers = best;
  for (int refit = 0; refit < 2; ++refit) {
    std::vector<size_t> idx;
    for (size_t i = 0; i < n; ++i)
      if (out.inliers[i]) idx.push_back(i);
    if (idx.size() < 4) break;
    Mat3 G;
    try {
      G = dlt_core(p_star, p, idx);
    } catch (const std::invalid_argument &) {
      break;
    }
    out.G = G;
    const std::vector<double> e = transfer_errors(G, p_star, p, n);
    size_t count = 0;
    std::vector<uint8_t> inl(n);
    for (size_t i = 0; i < n; ++i) count += (inl[i] = e[i] < thr);
    if (count < min_consensus) break;
    out.inliers = inl;
  }
  if (out.G == Mat3{}) {
    throw std::runtime_error("RANSAC consensus set is degenerate");
  }
  return out;
}

HomographyDecomposition decompose_homography(const Mat3 &H_in, const double *x_star, const double *x, size_t n,
                                             const double *n_ref_in)
{
  if (n < 1) throw std::invalid_argument("decompose_homography needs at least one correspondence");
  for (double h : H_in) {
    if (!std::isfinite(h)) throw std::invalid_argument("H has non-finite entries");
  }
  Vec3 n_ref = {0, 0, 1};
  if (n_ref_in) {
    n_ref = {n_ref_in[0], n_ref_in[1], n_ref_in[2]};
    const double nn = std::sqrt(dot3(n_ref, n_ref));
    if (!(nn > 1e-12) || !std::isfinite(nn)) throw std::invalid_argument("reference_normal must be a non-zero vector");
    n_ref = normalized(n_ref);
  }
  // H is defined up to scale: work on H / max|h|, with entries below 1e-200 of the largest set to 0 (subnormal
  // numbers make the SVD return a non-orthogonal basis: found by tests/test_fuzz_native.py).
  double hmax = 0.0;
  for (double h : H_in) hmax = std::max(hmax, std::fabs(h));
  if (!(hmax > 0.0)) throw std::invalid_argument("H is singular (rank < 3): not a homography between two views of a plane");
  Mat3 H_scaled;
  for (int k = 0; k < 9; ++k) {
    const double h = H_in[k] / hmax;
    H_scaled[k] = std::fabs(h) < 1e-200 ? 0.0 : h;
  }
  vpMatrix Hm(3, 3);
  for (int k = 0; k < 9; ++k) Hm[k / 3][k % 3] = H_scaled[k];
  vpMatrix U, V;
  vpColVector w;
  sorted_svd(Hm, U, w, V);
  if (!(w[2] > 1e-12 * w[0])) {
    throw std::invalid_argument("H is singular (rank < 3): not a homography between two views of a plane");
  }
  // Scale so that the middle singular value is 1: then H = R + t n^T exactly for noise-free data.
  HomographyDecomposition out;
  Mat3 H;
  for (int k = 0; k < 9; ++k) H[k] = H_scaled[k] / w[1];
  // Sign: Z x = Z* H x*, so (H x*)_z = Z / Z* > 0 on the correspondences.
  double side = 0;
  for (size_t i = 0; i < n; ++i) side += mat_vec(H, {x_star[2 * i], x_star[2 * i + 1], 1.0})[2];
  if (side < 0) {
    for (double &h : H) h = -h;
  }
  out.H = H;
  const double s1 = w[0] / w[1], s3 = w[2] / w[1];

  auto count_violations = [&](const Mat3 &R, const Vec3 &ns) {
    const Vec3 nc = mat_vec(R, ns);
    int bad = 0;
    for (size_t i = 0; i < n; ++i) {
      if (dot3(ns, {x_star[2 * i], x_star[2 * i + 1], 1.0}) <= 0) ++bad;
      else if (dot3(nc, {x[2 * i], x[2 * i + 1], 1.0}) <= 0) ++bad;
    }
    return bad;
  };

  if (s1 - s3 < 1e-9) {
    // All singular values equal: H is a rotation, t = 0, and the plane is not observable.
    out.pure_rotation = true;
    vpMatrix Hn(3, 3);
    for (int k = 0; k < 9; ++k) Hn[k / 3][k % 3] = H[k];
    vpMatrix Uh, Vh;
    vpColVector wh;
    sorted_svd(Hn, Uh, wh, Vh);
    vpMatrix R = closest_rotation(Uh, Vh);
    HomographySolution sol;
    for (int k = 0; k < 9; ++k) sol.R[k] = R[k / 3][k % 3];
    sol.t_over_d = {0, 0, 0};
    sol.n_star = n_ref;
    sol.violations = count_violations(sol.R, sol.n_star);
    out.solutions.push_back(sol);
    return out;
  }

  // H^T H = V diag(s1^2, 1, s3^2) V^T (V from the SVD of H).
  Vec3 v1 = {V[0][0], V[1][0], V[2][0]}, v2 = {V[0][1], V[1][1], V[2][1]}, v3 = {V[0][2], V[1][2], V[2][2]};
  if (dot3(cross(v1, v2), v3) < 0) v3 = {-v3[0], -v3[1], -v3[2]};
  const double a = std::sqrt(std::max(0.0, 1 - s3 * s3)), b = std::sqrt(std::max(0.0, s1 * s1 - 1));
  const double c = std::sqrt(s1 * s1 - s3 * s3);
  const Vec3 u1 = {(a * v1[0] + b * v3[0]) / c, (a * v1[1] + b * v3[1]) / c, (a * v1[2] + b * v3[2]) / c};
  const Vec3 u2 = {(a * v1[0] - b * v3[0]) / c, (a * v1[1] - b * v3[1]) / c, (a * v1[2] - b * v3[2]) / c};
  // The two vectors v2 and u (u1 or u2) keep their length under H: R maps them to H v2 and H u.
  for (const Vec3 &u : {u1, u2}) {
    const Vec3 nrm = cross(v2, u);
    const Vec3 Hv2 = mat_vec(H, v2), Hu = mat_vec(H, u);
    const Vec3 Hn = cross(Hv2, Hu);
    // R = W U^T with U = [v2, u, v2 x u] and W = [H v2, H u, H v2 x H u].
    Mat3 R{};
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) R[3 * i + j] = Hv2[i] * v2[j] + Hu[i] * u[j] + Hn[i] * nrm[j];
    // With noise W is only nearly orthonormal: take the closest rotation.
    {
      vpMatrix Rm(3, 3), Ur, Vr;
      vpColVector wr;
      for (int k = 0; k < 9; ++k) Rm[k / 3][k % 3] = R[k];
      sorted_svd(Rm, Ur, wr, Vr);
      vpMatrix Rc = closest_rotation(Ur, Vr);
      for (int k = 0; k < 9; ++k) R[k] = Rc[k / 3][k % 3];
    }
    // t = (H - R) n.
    Mat3 D;
    for (int k = 0; k < 9; ++k) D[k] = H[k] - R[k];
    const Vec3 t = mat_vec(D, nrm);
    for (int sign : {1, -1}) {
      HomographySolution sol;
      sol.R = R;
      sol.n_star = {sign * nrm[0], sign * nrm[1], sign * nrm[2]};
      sol.t_over_d = {sign * t[0], sign * t[1], sign * t[2]};
      sol.violations = count_violations(sol.R, sol.n_star);
      out.solutions.push_back(sol);
    }
  }
  // Best first: fewest correspondences behind a camera, then the normal closest to the reference one.
  std::stable_sort(out.solutions.begin(), out.solutions.end(),
                   [&](const HomographySolution &p, const HomographySolution &q) {
                     if (p.violations != q.violations) return p.violations < q.violations;
                     return dot3(p.n_star, n_ref) > dot3(q.n_star, n_ref);
                   });
  return out;
}

bool is_rotation(const Mat3 &R)
{
  double worst = 0.0;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      double dot = 0.0;
      for (int k = 0; k < 3; ++k) dot += R[3 * i + k] * R[3 * j + k];
      worst = std::max(worst, std::fabs(dot - (i == j ? 1.0 : 0.0)));
    }
  }
  const double det = R[0] * (R[4] * R[8] - R[5] * R[7]) - R[1] * (R[3] * R[8] - R[5] * R[6]) +
                     R[2] * (R[3] * R[7] - R[4] * R[6]);
  return worst < 1e-6 && det > 0.0;
}

std::vector<RunHomography> run_homographies(const double *p_star, const double *p, size_t m, size_t n_runs,
                                            const double intrinsics[4], const double *n_ref)
{
  const double px = intrinsics[0], py = intrinsics[1], u0 = intrinsics[2], v0 = intrinsics[3];
  std::vector<double> x_star(2 * m), x(2 * m);
  for (size_t i = 0; i < m; ++i) {
    x_star[2 * i] = (p_star[2 * i] - u0) / px;
    x_star[2 * i + 1] = (p_star[2 * i + 1] - v0) / py;
  }
  std::vector<RunHomography> out(n_runs);
  for (size_t j = 0; j < n_runs; ++j) {
    const double *pj = p + 2 * m * j;
    RunHomography &r = out[j];
    try {
      NumericGuard guard;
      const Mat3 G = homography_dlt(p_star, pj, m);
      double norm2 = 0.0;
      for (double g : G) {
        if (!std::isfinite(g)) throw std::runtime_error("homography estimation failed: non-finite result");
        norm2 += g * g;
      }
      if (!(norm2 > 0.0)) throw std::runtime_error("homography estimation failed: the points determine no homography");
      // H = A^-1 G A
      const Mat3 A = {px, 0.0, u0, 0.0, py, v0, 0.0, 0.0, 1.0};
      const Mat3 A_inv = {1.0 / px, 0.0, -u0 / px, 0.0, 1.0 / py, -v0 / py, 0.0, 0.0, 1.0};
      const Mat3 H = mul(A_inv, mul(G, A));
      for (size_t i = 0; i < m; ++i) {
        x[2 * i] = (pj[2 * i] - u0) / px;
        x[2 * i + 1] = (pj[2 * i + 1] - v0) / py;
      }
      const double *ref = n_ref + 3 * j;
      r.decomposition = decompose_homography(H, x_star.data(), x.data(), m, std::isnan(ref[0]) ? nullptr : ref);
      guard.check("homography decomposition");
      for (const auto &s : r.decomposition.solutions) {
        if (!is_rotation(s.R)) {
          throw std::runtime_error("homography decomposition failed: the result is not a rotation (degenerate input)");
        }
      }
      r.ok = !r.decomposition.solutions.empty();
      if (!r.ok) r.error = "homography decomposition failed: no solution";
    } catch (const std::exception &e) {
      r.ok = false;
      r.error = e.what();
    }
  }
  return out;
}

} // namespace vsp

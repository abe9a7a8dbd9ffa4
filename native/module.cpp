// vsp._core: the per-pixel and geometric work of vsp on ViSP (detection, tracking, pose, homography).
// No control logic here. The typed interface and its documentation are in vsp/_core.pyi.
#include <algorithm>
#include <cmath>
#include <optional>
#include <cstdlib>
#include <stdexcept>
#include <utility>
#include <vector>

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <visp3/core/vpException.h>
#include <visp3/core/vpHomogeneousMatrix.h>

#include "visp_compat.hpp"
#include "apriltag.hpp"
#include "arrays.hpp"
#include "homography.hpp"
#include "numeric_guard.hpp"
#include "planar_pose.hpp"
#include "pose.hpp"
#include "pseudo_inverse.hpp"
#include "refine.hpp"
#include "render.hpp"
#include "tracker.hpp"

namespace py = pybind11;

#define VSP_STRINGIFY(x) #x
#define VSP_MACRO_STRINGIFY(x) VSP_STRINGIFY(x)

namespace {

struct Frame {
  const unsigned char *pixels;
  unsigned int height, width;
};

Frame frame_from(const py::handle &image)
{
  py::buffer_info buf = vsp::require_gray_image(image, "image");
  return Frame{static_cast<const unsigned char *>(buf.ptr), static_cast<unsigned int>(buf.shape[0]),
               static_cast<unsigned int>(buf.shape[1])};
}

py::tuple to_numpy(const std::vector<vsp::TagDetection> &found)
{
  const auto n = static_cast<py::ssize_t>(found.size());
  py::array_t<int32_t> ids(n);
  py::array_t<double> corners({n, py::ssize_t(4), py::ssize_t(2)});
  auto id_view = ids.mutable_unchecked<1>();
  auto c_view = corners.mutable_unchecked<3>();
  for (py::ssize_t i = 0; i < n; ++i) {
    id_view(i) = found[i].id;
    for (int k = 0; k < 4; ++k) {
      c_view(i, k, 0) = found[i].corners[k][0];
      c_view(i, k, 1) = found[i].corners[k][1];
    }
  }
  return py::make_tuple(ids, corners);
}

py::tuple detect(vsp::AprilTagDetector &self, const py::handle &image)
{
  // Validate and keep a reference: the buffer must outlive the GIL-free section.
  py::object keep = py::reinterpret_borrow<py::object>(image);
  Frame f = frame_from(image);
  std::vector<vsp::TagDetection> found;
  {
    py::gil_scoped_release release;
    found = self.detect(f.pixels, f.height, f.width);
  }
  return to_numpy(found);
}

vsp::PixelRect rect_from(const py::handle &roi, const Frame &f)
{
  std::vector<long> r;
  try {
    // Only integers (Python's or numpy's: __index__); a float or complex entry is refused, not truncated.
    if (!py::isinstance<py::sequence>(roi)) throw py::cast_error();
    for (const py::handle item : py::reinterpret_borrow<py::sequence>(roi)) {
      if (!PyIndex_Check(item.ptr())) throw py::cast_error();
      r.push_back(item.cast<long>());
    }
  } catch (const py::cast_error &) {
    throw py::type_error("roi: expected a sequence of 4 integers (x, y, width, height)");
  } catch (const py::error_already_set &) {  // a sequence that cannot be iterated (a 0-d array)
    throw py::type_error("roi: expected a sequence of 4 integers (x, y, width, height)");
  }
  if (r.size() != 4) throw py::value_error("roi: expected (x, y, width, height)");
  // Compared without forming r[0] + r[2] (which can overflow for huge integers).
  if (r[0] < 0 || r[1] < 0 || r[2] < 1 || r[3] < 1 || r[0] > static_cast<long>(f.width) ||
      r[1] > static_cast<long>(f.height) || r[2] > static_cast<long>(f.width) - r[0] ||
      r[3] > static_cast<long>(f.height) - r[1]) {
    throw py::value_error("roi: (x, y, width, height) must lie inside the " + std::to_string(f.width) + "x" +
                          std::to_string(f.height) + " image");
  }
  vsp::PixelRect out;
  out.x = static_cast<int>(r[0]);
  out.y = static_cast<int>(r[1]);
  out.width = static_cast<int>(r[2]);
  out.height = static_cast<int>(r[3]);
  return out;
}

py::tuple detect_roi(vsp::AprilTagDetector &self, const py::handle &image, const py::handle &roi)
{
  py::object keep = py::reinterpret_borrow<py::object>(image);
  Frame f = frame_from(image);
  vsp::PixelRect rect = rect_from(roi, f);
  std::vector<vsp::TagDetection> found;
  {
    py::gil_scoped_release release;
    found = self.detect_roi(f.pixels, f.height, f.width, rect);
  }
  return to_numpy(found);
}

py::tuple track(vsp::TagTrackerCore &self, const py::handle &image)
{
  py::object keep = py::reinterpret_borrow<py::object>(image);
  Frame f = frame_from(image);
  vsp::TrackResult r;
  {
    py::gil_scoped_release release;
    r = self.process(f.pixels, f.height, f.width);
  }
  py::tuple arrays = to_numpy(r.tags);
  return py::make_tuple(arrays[0], arrays[1], r.path == vsp::SearchPath::Roi ? "roi" : "full");
}

py::tuple refine_corners(const py::handle &image, const py::handle &corners, const std::string &family)
{
  py::object keep = py::reinterpret_borrow<py::object>(image);
  Frame f = frame_from(image);
  auto c = vsp::require_points(corners, 2, "corners");
  if (c.shape(0) != 4) throw py::value_error("corners: expected shape (4, 2)");
  const int cells = vsp::classic_layout_cells(family);
  if (cells == 0) {
    vsp::family_from_name(family); // unknown or unavailable family: its own message
    throw py::value_error("refine_corners is not supported for family '" + family + "'");
  }
  double q[4][2];
  for (int k = 0; k < 4; ++k) {
    q[k][0] = c.at(k, 0);
    q[k][1] = c.at(k, 1);
  }
  bool ok;
  {
    py::gil_scoped_release release;
    ok = vsp::refine_tag_corners(f.pixels, f.height, f.width, cells, q);
  }
  py::array_t<double> out({py::ssize_t(4), py::ssize_t(2)});
  auto v = out.mutable_unchecked<2>();
  for (int k = 0; k < 4; ++k) {
    v(k, 0) = q[k][0];
    v(k, 1) = q[k][1];
  }
  return py::make_tuple(out, ok);
}

py::array_t<double> to_numpy(const vpHomogeneousMatrix &M)
{
  py::array_t<double> out({py::ssize_t(4), py::ssize_t(4)});
  auto v = out.mutable_unchecked<2>();
  for (unsigned int i = 0; i < 4; ++i)
    for (unsigned int j = 0; j < 4; ++j) v(i, j) = M[i][j];
  return out;
}

py::array_t<double> mat3_to_numpy(const vsp::Mat3 &M)
{
  py::array_t<double> out({py::ssize_t(3), py::ssize_t(3)});
  auto v = out.mutable_unchecked<2>();
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) v(i, j) = M[3 * i + j];
  return out;
}

py::array_t<double> vec3_to_numpy(const vsp::Vec3 &a)
{
  py::array_t<double> out(3);
  auto v = out.mutable_unchecked<1>();
  for (int i = 0; i < 3; ++i) v(i) = a[i];
  return out;
}

vsp::Intrinsics intrinsics_from(double px, double py, double u0, double v0)
{
  for (double x : {px, py, u0, v0}) {
    if (!std::isfinite(x)) {
      throw py::value_error("intrinsics must be finite");
    }
  }
  if (px <= 0 || py <= 0) {
    throw py::value_error("intrinsics: px and py must be > 0");
  }
  return vsp::Intrinsics{px, py, u0, v0};
}

// A rotation crossing the boundary is finite and orthonormal with det +1.
void require_rotation(const vsp::Mat3 &R, const char *what)
{
  if (!vsp::is_rotation(R)) {
    throw std::runtime_error(std::string(what) + " failed: the result is not a rotation (degenerate input)");
  }
}

// A pose result crossing the boundary is a finite rigid transformation with a finite residual.
void require_rigid(const vpHomogeneousMatrix &M, double residual_px)
{
  for (unsigned int i = 0; i < 4; ++i)
    for (unsigned int j = 0; j < 4; ++j)
      if (!std::isfinite(M[i][j])) throw std::runtime_error("pose estimation failed: non-finite pose");
  // ViSP's virtual visual servoing can return a non-rotation on degenerate points (e.g. repeated ones).
  double worst = 0.0, det = 0.0;
  for (unsigned int i = 0; i < 3; ++i) {
    for (unsigned int j = 0; j < 3; ++j) {
      double dot = 0.0;
      for (unsigned int k = 0; k < 3; ++k) dot += M[i][k] * M[j][k];
      worst = std::max(worst, std::fabs(dot - (i == j ? 1.0 : 0.0)));
    }
  }
  det = M[0][0] * (M[1][1] * M[2][2] - M[1][2] * M[2][1]) - M[0][1] * (M[1][0] * M[2][2] - M[1][2] * M[2][0]) +
        M[0][2] * (M[1][0] * M[2][1] - M[1][1] * M[2][0]);
  if (!(worst < 1e-6) || !(det > 0.0)) {
    throw std::runtime_error("pose estimation failed: degenerate correspondences (the result is not a rotation)");
  }
  if (!(residual_px >= 0.0) || !std::isfinite(residual_px)) {
    throw std::runtime_error("pose estimation failed: non-finite reprojection error (points at infinity?)");
  }
}

void require_same_length(py::ssize_t a, py::ssize_t b, const char *na, const char *nb)
{
  if (a != b) {
    throw py::value_error(std::string(na) + " and " + nb + " differ in length: " + std::to_string(a) + " vs " +
                          std::to_string(b));
  }
}

py::tuple estimate_pose(const py::handle &object_points, const py::handle &image_points, double px, double py_,
                        double u0, double v0)
{
  auto obj = vsp::require_points(object_points, 3, "object_points", 4);
  auto img = vsp::require_points(image_points, 2, "image_points", 4);
  require_same_length(obj.shape(0), img.shape(0), "object_points", "image_points");
  vsp::Intrinsics cam = intrinsics_from(px, py_, u0, v0);
  vsp::PoseResult r;
  {
    py::gil_scoped_release release;
    vsp::NumericGuard guard;
    r = vsp::estimate_pose(obj.data(), img.data(), static_cast<size_t>(obj.shape(0)), cam);
    guard.check("pose estimation");
  }
  require_rigid(r.cMo, r.residual_px);
  return py::make_tuple(to_numpy(r.cMo), r.residual_px);
}

using CDoubles = py::array_t<double, py::array::c_style | py::array::forcecast>;

std::string shape_of(const py::array &a)
{
  std::string s = "(";
  for (py::ssize_t i = 0; i < a.ndim(); ++i) s += (i ? ", " : "") + std::to_string(a.shape(i));
  return s + ")";
}

// A real-valued array as float64 C-contiguous: the array itself when it is one (no copy), else a converted copy.
CDoubles real_array(const py::handle &obj, const char *name)
{
  py::object as_array;
  try {
    as_array = py::module_::import("numpy").attr("asarray")(obj);
  } catch (const py::error_already_set &) {
    throw py::type_error(std::string(name) + ": expected a real-valued array");
  }
  py::dtype dt = py::reinterpret_borrow<py::array>(as_array).dtype();
  const char kind = dt.kind();
  if (kind != 'f' && kind != 'i' && kind != 'u') {
    throw py::type_error(std::string(name) + ": expected a real-valued array, got dtype " +
                         py::str(dt).cast<std::string>());
  }
  CDoubles arr = CDoubles::ensure(as_array);
  if (!arr) {
    PyErr_Clear();
    throw py::type_error(std::string(name) + ": expected a real-valued array");
  }
  return arr;
}

// N runs of a planar target's pose in one call: float64 C-contiguous inputs are read in place (others converted).
py::tuple planar_poses(const py::handle &points_o_, const py::handle &xy_, double step_tol, int max_iterations)
{
  const CDoubles points_o = real_array(points_o_, "points_o");
  const CDoubles xy = real_array(xy_, "xy");
  if (!(step_tol >= 0.0)) throw py::value_error("step_tol: expected a number >= 0, got " + std::to_string(step_tol));
  if (max_iterations < 0) {
    throw py::value_error("max_iterations: expected an integer >= 0, got " + std::to_string(max_iterations));
  }
  if (points_o.ndim() != 2 || points_o.shape(1) != 3) {
    throw py::value_error("points_o: expected shape (m, 3), got " + shape_of(points_o));
  }
  if (xy.ndim() != 3 || xy.shape(2) != 2 || xy.shape(1) != points_o.shape(0)) {
    throw py::value_error("xy: expected shape (N, " + std::to_string(points_o.shape(0)) + ", 2), got " +
                          shape_of(xy));
  }
  const py::ssize_t n = xy.shape(0);
  py::array_t<double> cMo({n, py::ssize_t(4), py::ssize_t(4)});
  py::array_t<int32_t> status(n);
  const double *p = points_o.data(), *q = xy.data();
  double *out = cMo.mutable_data();
  int32_t *st = status.mutable_data();
  {
    py::gil_scoped_release release;
    vsp::planar_poses(p, static_cast<size_t>(points_o.shape(0)), q, static_cast<size_t>(n), {step_tol, max_iterations},
                      out, st);
  }
  return py::make_tuple(cMo, status);
}

// Pseudo-inverses of N matrices in one call: float64 C-contiguous input is read in place (others converted).
py::tuple pseudo_inverses(const py::handle &L_)
{
  const CDoubles L = real_array(L_, "L");
  if (L.ndim() != 3) throw py::value_error("L: expected shape (N, rows, cols), got " + shape_of(L));
  const py::ssize_t n = L.shape(0), rows = L.shape(1), cols = L.shape(2);
  py::array_t<double> P({n, cols, rows});
  py::array_t<double> cond(n);
  const double *l = L.data();
  double *p = P.mutable_data(), *c = cond.mutable_data();
  {
    py::gil_scoped_release release;
    vsp::pseudo_inverses(l, static_cast<size_t>(n), static_cast<size_t>(rows), static_cast<size_t>(cols), p, c);
  }
  return py::make_tuple(P, cond);
}

py::list estimate_pose_hypotheses(const py::handle &object_points, const py::handle &image_points, double px,
                                  double py_, double u0, double v0)
{
  auto obj = vsp::require_points(object_points, 3, "object_points", 4);
  auto img = vsp::require_points(image_points, 2, "image_points", 4);
  require_same_length(obj.shape(0), img.shape(0), "object_points", "image_points");
  vsp::Intrinsics cam = intrinsics_from(px, py_, u0, v0);
  std::vector<vsp::PoseResult> rs;
  {
    py::gil_scoped_release release;
    vsp::NumericGuard guard;
    rs = vsp::estimate_planar_pose_hypotheses(obj.data(), img.data(), static_cast<size_t>(obj.shape(0)), cam);
    guard.check("pose estimation");
  }
  for (const auto &r : rs) require_rigid(r.cMo, r.residual_px);
  py::list out;
  for (const auto &r : rs) out.append(py::make_tuple(to_numpy(r.cMo), r.residual_px));
  return out;
}

py::tuple estimate_homography(const py::handle &p_star, const py::handle &p, const std::string &method,
                              double threshold, int max_iterations, double confidence, uint64_t seed)
{
  auto a = vsp::require_points(p_star, 2, "p_star", 4);
  auto b = vsp::require_points(p, 2, "p", 4);
  require_same_length(a.shape(0), b.shape(0), "p_star", "p");
  const size_t n = static_cast<size_t>(a.shape(0));
  py::array_t<bool> inliers(static_cast<py::ssize_t>(n));
  auto iv = inliers.mutable_unchecked<1>();
  vsp::Mat3 G;
  if (method == "dlt") {
    {
      py::gil_scoped_release release;
      vsp::NumericGuard guard;
      G = vsp::homography_dlt(a.data(), b.data(), n);
      guard.check("homography estimation");
    }
    for (size_t i = 0; i < n; ++i) iv(static_cast<py::ssize_t>(i)) = true;
  } else if (method == "ransac") {
    vsp::RansacParams params;
    params.threshold = threshold;
    params.max_iterations = max_iterations;
    params.confidence = confidence;
    params.seed = seed;
    vsp::RobustHomography r;
    {
      py::gil_scoped_release release;
      vsp::NumericGuard guard;
      r = vsp::homography_ransac(a.data(), b.data(), n, params);
      guard.check("homography estimation");
    }
    G = r.G;
    for (size_t i = 0; i < n; ++i) iv(static_cast<py::ssize_t>(i)) = r.inliers[i] != 0;
  } else {
    throw py::value_error("method must be 'dlt' or 'ransac', got '" + method + "'");
  }
  double norm2 = 0.0;
  for (double g : G) {
    if (!std::isfinite(g)) throw std::runtime_error("homography estimation failed: non-finite result");
    norm2 += g * g;
  }
  // A zero matrix is no homography (points so far apart in scale that the normalised system underflows).
  if (!(norm2 > 0.0)) throw std::runtime_error("homography estimation failed: the points determine no homography");
  return py::make_tuple(mat3_to_numpy(G), inliers);
}

py::array_t<double> homography_transfer_errors(const py::handle &G, const py::handle &p_star, const py::handle &p)
{
  auto g = vsp::require_points(G, 3, "G");
  if (g.shape(0) != 3) throw py::value_error("G: expected shape (3, 3)");
  auto a = vsp::require_points(p_star, 2, "p_star");
  auto b = vsp::require_points(p, 2, "p");
  require_same_length(a.shape(0), b.shape(0), "p_star", "p");
  vsp::Mat3 M;
  for (int k = 0; k < 9; ++k) M[k] = g.data()[k];
  std::vector<double> e = vsp::transfer_errors(M, a.data(), b.data(), static_cast<size_t>(a.shape(0)));
  py::array_t<double> out(static_cast<py::ssize_t>(e.size()));
  std::copy(e.begin(), e.end(), out.mutable_data());
  return out;
}

py::tuple decompose_homography(const py::handle &H, const py::handle &x_star, const py::handle &x,
                               const py::handle &reference_normal)
{
  auto h = vsp::require_points(H, 3, "H");
  if (h.shape(0) != 3) throw py::value_error("H: expected shape (3, 3)");
  auto a = vsp::require_points(x_star, 2, "x_star", 1);
  auto b = vsp::require_points(x, 2, "x", 1);
  require_same_length(a.shape(0), b.shape(0), "x_star", "x");
  std::optional<std::array<double, 3> > nref;
  if (!reference_normal.is_none()) {
    py::object as_row;
    try {
      as_row = py::module_::import("numpy").attr("reshape")(reference_normal, py::make_tuple(1, -1));
    } catch (const py::error_already_set &) {
      throw py::type_error("reference_normal: expected 3 real numbers");
    }
    auto r = vsp::require_points(as_row, 3, "reference_normal", 1);
    if (r.shape(0) != 1) throw py::value_error("reference_normal: expected 3 numbers");
    nref = std::array<double, 3>{r.at(0, 0), r.at(0, 1), r.at(0, 2)};
  }
  vsp::Mat3 M;
  for (int k = 0; k < 9; ++k) M[k] = h.data()[k];
  vsp::HomographyDecomposition d;
  {
    py::gil_scoped_release release;
    vsp::NumericGuard guard;
    d = vsp::decompose_homography(M, a.data(), b.data(), static_cast<size_t>(a.shape(0)),
                                  nref ? nref->data() : nullptr);
    guard.check("homography decomposition");
  }
  for (const auto &s : d.solutions) require_rotation(s.R, "homography decomposition");
  py::list sols;
  for (const auto &s : d.solutions) {
    sols.append(py::make_tuple(mat3_to_numpy(s.R), vec3_to_numpy(s.t_over_d), vec3_to_numpy(s.n_star),
                               s.violations));
  }
  return py::make_tuple(mat3_to_numpy(d.H), sols, d.pure_rotation);
}

// The homographies of N runs between their desired and current pixels, decomposed with each run's reference normal
// (a NaN row: the optical axis); a run whose estimate fails gets ok = False and the reason, the others are kept.
py::tuple run_homographies(const py::handle &p_star_, const py::handle &p_, double px, double py_, double u0,
                           double v0, const py::handle &reference_normals_)
{
  auto a = vsp::require_points(p_star_, 2, "p_star", 4);
  const py::ssize_t m = a.shape(0);
  const CDoubles p = real_array(p_, "p");
  if (p.ndim() != 3 || p.shape(1) != m || p.shape(2) != 2) {
    throw py::value_error("p: expected shape (N, " + std::to_string(m) + ", 2), got " + shape_of(p));
  }
  const py::ssize_t n = p.shape(0);
  const CDoubles nref = real_array(reference_normals_, "reference_normals");
  if (nref.ndim() != 2 || nref.shape(0) != n || nref.shape(1) != 3) {
    throw py::value_error("reference_normals: expected shape (" + std::to_string(n) + ", 3), got " + shape_of(nref));
  }
  const vsp::Intrinsics cam = intrinsics_from(px, py_, u0, v0);
  const double K[4] = {cam.px, cam.py, cam.u0, cam.v0};
  std::vector<vsp::RunHomography> rs;
  {
    py::gil_scoped_release release;
    rs = vsp::run_homographies(a.data(), p.data(), static_cast<size_t>(m), static_cast<size_t>(n), K, nref.data());
  }
  py::array_t<bool> ok(n), pure(n);
  py::array_t<int> violations(n);
  py::array_t<double> H({n, py::ssize_t(3), py::ssize_t(3)}), R({n, py::ssize_t(3), py::ssize_t(3)});
  py::array_t<double> t({n, py::ssize_t(3)}), n_star({n, py::ssize_t(3)});
  bool *o = ok.mutable_data(), *q = pure.mutable_data();
  int *v = violations.mutable_data();
  double *h = H.mutable_data(), *r = R.mutable_data(), *tt = t.mutable_data(), *nn = n_star.mutable_data();
  py::list errors;
  for (py::ssize_t j = 0; j < n; ++j) {
    const vsp::RunHomography &run = rs[static_cast<size_t>(j)];
    o[j] = run.ok;
    errors.append(run.error);
    const vsp::HomographyDecomposition &d = run.decomposition;
    q[j] = run.ok && d.pure_rotation;
    v[j] = run.ok ? d.solutions[0].violations : 0;
    for (int k = 0; k < 9; ++k) {
      h[9 * j + k] = run.ok ? d.H[k] : (k % 4 == 0 ? 1.0 : 0.0);
      r[9 * j + k] = run.ok ? d.solutions[0].R[k] : (k % 4 == 0 ? 1.0 : 0.0);
    }
    for (int k = 0; k < 3; ++k) {
      tt[3 * j + k] = run.ok ? d.solutions[0].t_over_d[k] : 0.0;
      nn[3 * j + k] = run.ok ? d.solutions[0].n_star[k] : (k == 2 ? 1.0 : 0.0);
    }
  }
  return py::make_tuple(ok, errors, H, R, t, n_star, violations, pure);
}

vsp::DetectorSettings detector_settings(const std::string &family, float quad_decimate, float quad_sigma,
                                        int threads, bool refine_edges, double decode_sharpening,
                                        bool refine_corners)
{
  vsp::DetectorSettings s;
  s.family = family;
  s.quad_decimate = quad_decimate;
  s.quad_sigma = quad_sigma;
  s.threads = threads;
  s.refine_edges = refine_edges;
  s.decode_sharpening = decode_sharpening;
  s.refine_corners = refine_corners;
  return s;
}


// The absolute pixel coordinates (x, y) of an array's first pixel: two integers, at most 1e9 in size.
std::pair<long, long> origin_from(const py::handle &origin)
{
  long x0 = 0, y0 = 0;
  try {
    if (!py::isinstance<py::sequence>(origin)) throw py::cast_error();
    auto seq = py::reinterpret_borrow<py::sequence>(origin);
    if (seq.size() != 2 || !PyIndex_Check(seq[0].ptr()) || !PyIndex_Check(seq[1].ptr())) throw py::cast_error();
    x0 = seq[0].cast<long>();
    y0 = seq[1].cast<long>();
  } catch (const py::cast_error &) {
    throw py::type_error("origin: expected two integers (x, y)");
  }
  if (std::labs(x0) > 1000000000L || std::labs(y0) > 1000000000L) {
    throw py::value_error("origin: coordinates beyond 1e9 pixels");
  }
  return {x0, y0};
}

// Coefficients of the renderer's tests stay finite (so each test stays monotone along a row) when the entries of its
// matrices and vertices are at most this large (with origins up to 1e9 and textures up to 1e5 cells a side).
constexpr double kRenderMaxEntry = 1e100;

void require_render_range(const py::array_t<double, py::array::c_style> &a, const std::string &name)
{
  const double *p = a.data();
  for (py::ssize_t i = 0; i < a.size(); ++i) {
    if (std::fabs(p[i]) > kRenderMaxEntry) {
      throw py::value_error(name + ": entries beyond 1e100 in size");
    }
  }
}

void warp_texture_nearest(const py::handle &dst, const py::handle &origin, const py::handle &texture,
                          const py::handle &texel_from_pixel)
{
  py::object keep_dst = py::reinterpret_borrow<py::object>(dst);
  py::object keep_tex = py::reinterpret_borrow<py::object>(texture);
  py::buffer_info out = vsp::require_gray_image(dst, "dst");
  if (out.readonly) throw py::value_error("dst: the array is read-only");
  py::buffer_info tex = vsp::require_gray_image(texture, "texture");
  const auto [x0, y0] = origin_from(origin);
  auto H = vsp::require_points(texel_from_pixel, 3, "texel_from_pixel", 3);
  if (H.shape(0) != 3) throw py::value_error("texel_from_pixel: expected shape (3, 3)");
  require_render_range(H, "texel_from_pixel");
  double h[9];
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) h[3 * r + c] = H.at(r, c);
  }
  {
    py::gil_scoped_release release;
    vsp::warp_nearest(static_cast<uint8_t *>(out.ptr), static_cast<long>(out.shape[0]), static_cast<long>(out.shape[1]),
                      out.strides[0], x0, y0, static_cast<const uint8_t *>(tex.ptr), static_cast<long>(tex.shape[0]),
                      static_cast<long>(tex.shape[1]), tex.strides[0], h);
  }
}

void fill_convex_polygon(const py::handle &dst, const py::handle &origin, const py::handle &vertices, int value)
{
  py::object keep_dst = py::reinterpret_borrow<py::object>(dst);
  py::buffer_info out = vsp::require_gray_image(dst, "dst");
  if (out.readonly) throw py::value_error("dst: the array is read-only");
  const auto [x0, y0] = origin_from(origin);
  auto v = vsp::require_points(vertices, 2, "vertices", 3);
  require_render_range(v, "vertices");
  if (value < 0 || value > 255) throw py::value_error("value: expected 0..255, got " + std::to_string(value));
  {
    py::gil_scoped_release release;
    vsp::fill_convex(static_cast<uint8_t *>(out.ptr), static_cast<long>(out.shape[0]), static_cast<long>(out.shape[1]),
                     out.strides[0], x0, y0, v.data(), static_cast<long>(v.shape(0)), static_cast<uint8_t>(value));
  }
}

// A writable 2-D uint8 array whose pixels in a row are adjacent (a C-contiguous array, or a view of its rows and
// columns: frame[y0:y1, x0:x1]).
py::buffer_info require_writable_rows(const py::handle &obj, const char *name)
{
  if (!py::isinstance<py::array>(obj)) {
    throw py::type_error(std::string(name) + ": expected a numpy.ndarray of dtype uint8");
  }
  py::array arr = py::reinterpret_borrow<py::array>(obj);
  if (!arr.dtype().is(py::dtype::of<uint8_t>())) {
    throw py::type_error(std::string(name) + ": expected dtype uint8, got " + py::str(arr.dtype()).cast<std::string>());
  }
  if (arr.ndim() != 2) throw py::value_error(std::string(name) + ": expected a 2-D (height, width) array");
  if (!arr.writeable()) throw py::value_error(std::string(name) + ": the array is read-only");
  if (arr.shape(1) > 1 && arr.strides(1) != 1) {
    throw py::value_error(std::string(name) + ": the pixels of a row must be adjacent (column stride 1)");
  }
  if (arr.shape(0) > 1 && arr.strides(0) < arr.shape(1)) {
    throw py::value_error(std::string(name) + ": rows must not overlap");
  }
  return arr.request(true);
}

void render_supersampled(const py::handle &dst, const py::handle &origin, int supersample, int background,
                         const py::sequence &layers)
{
  py::object keep_dst = py::reinterpret_borrow<py::object>(dst);
  py::buffer_info out = require_writable_rows(dst, "dst");
  const auto [x0, y0] = origin_from(origin);
  if (supersample < 1 || supersample > 64) {
    throw py::value_error("supersample: expected 1..64, got " + std::to_string(supersample));
  }
  if (background < 0 || background > 255) {
    throw py::value_error("background: expected 0..255, got " + std::to_string(background));
  }
  std::vector<vsp::Layer> parsed;
  std::vector<py::object> keep;  // the arrays the layers point into, alive while the GIL is released
  for (size_t i = 0; i < layers.size(); ++i) {
    const std::string where = "layers[" + std::to_string(i) + "]";
    py::object item = layers[i];
    if (!py::isinstance<py::tuple>(item) || py::len(item) != 3) {
      throw py::type_error(where + ": expected (\"fill\", vertices, value) or (\"warp\", texture, texel_from_pixel)");
    }
    py::tuple t = item.cast<py::tuple>();
    const std::string kind = py::str(t[0]).cast<std::string>();
    vsp::Layer l;
    if (kind == "fill") {
      auto v = vsp::require_points(t[1], 2, (where + " vertices").c_str(), 3);
      require_render_range(v, where + " vertices");
      const int value = t[2].cast<int>();
      if (value < 0 || value > 255) throw py::value_error(where + " value: expected 0..255");
      l.vertices = v.data();
      l.n_vertices = static_cast<long>(v.shape(0));
      l.value = static_cast<uint8_t>(value);
      keep.push_back(v);
    } else if (kind == "warp") {
      py::buffer_info tex = vsp::require_gray_image(t[1], (where + " texture").c_str());
      auto H = vsp::require_points(t[2], 3, (where + " texel_from_pixel").c_str(), 3);
      if (H.shape(0) != 3) throw py::value_error(where + " texel_from_pixel: expected shape (3, 3)");
      require_render_range(H, where + " texel_from_pixel");
      l.texture = static_cast<const uint8_t *>(tex.ptr);
      l.rows = static_cast<long>(tex.shape[0]);
      l.cols = static_cast<long>(tex.shape[1]);
      l.tex_stride = tex.strides[0];
      for (int r = 0; r < 3; ++r) {
        for (int c = 0; c < 3; ++c) l.H[3 * r + c] = H.at(r, c);
      }
      keep.push_back(py::reinterpret_borrow<py::object>(t[1]));
    } else {
      throw py::value_error(where + ": unknown layer kind '" + kind + "' (expected \"fill\" or \"warp\")");
    }
    parsed.push_back(l);
  }
  {
    py::gil_scoped_release release;
    vsp::render_supersampled(static_cast<uint8_t *>(out.ptr), static_cast<long>(out.shape[0]),
                             static_cast<long>(out.shape[1]), out.strides[0], x0, y0, supersample,
                             static_cast<uint8_t>(background), parsed);
  }
}
} // namespace

PYBIND11_MODULE(_core, m)
{
  m.doc() = "vsp native core: AprilTag detection and tracking, pose and homography estimation on ViSP";
  vsp::install_numeric_error_handler();

  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const std::invalid_argument &e) {
      PyErr_SetString(PyExc_ValueError, e.what());
    } catch (const vpException &e) {
      PyErr_SetString(PyExc_RuntimeError, (std::string("ViSP: ") + e.getMessage()).c_str());
    }
  });

  py::class_<vsp::AprilTagDetector>(m, "AprilTagDetector")
      .def(py::init([](const std::string &family, float quad_decimate, float quad_sigma, int threads,
                       bool refine_edges, double decode_sharpening, bool refine_corners) {
             return new vsp::AprilTagDetector(detector_settings(family, quad_decimate, quad_sigma, threads,
                                                                refine_edges, decode_sharpening, refine_corners));
           }),
           py::arg("family") = "tag36h11", py::arg("quad_decimate") = 1.0f, py::arg("quad_sigma") = 0.0f,
           py::arg("threads") = 1, py::arg("refine_edges") = true, py::arg("decode_sharpening") = 0.25,
           py::arg("refine_corners") = false)
      .def("detect", &detect, py::arg("image"))
      .def("detect_roi", &detect_roi, py::arg("image"), py::arg("roi"))
      .def_property_readonly("family", [](const vsp::AprilTagDetector &d) { return d.settings().family; })
      .def_property_readonly("quad_decimate", [](const vsp::AprilTagDetector &d) { return d.settings().quad_decimate; })
      .def_property_readonly("quad_sigma", [](const vsp::AprilTagDetector &d) { return d.settings().quad_sigma; })
      .def_property_readonly("threads", [](const vsp::AprilTagDetector &d) { return d.settings().threads; })
      .def_property_readonly("refine_edges", [](const vsp::AprilTagDetector &d) { return d.settings().refine_edges; })
      .def_property_readonly("decode_sharpening",
                             [](const vsp::AprilTagDetector &d) { return d.settings().decode_sharpening; })
      .def_property_readonly("refine_corners",
                             [](const vsp::AprilTagDetector &d) { return d.settings().refine_corners; });

  py::class_<vsp::TagTrackerCore>(m, "TagTrackerCore")
      .def(py::init([](const std::string &family, float quad_decimate, float quad_sigma, int threads,
                       bool refine_edges, double decode_sharpening, bool refine_corners, bool use_roi,
                       double roi_margin, double roi_min_margin_px, double roi_max_fraction, bool predict_motion,
                       float roi_quad_decimate, int redetect_interval) {
             vsp::TrackerSettings s;
             s.detector = detector_settings(family, quad_decimate, quad_sigma, threads, refine_edges,
                                            decode_sharpening, refine_corners);
             s.use_roi = use_roi;
             s.roi_margin = roi_margin;
             s.roi_min_margin_px = roi_min_margin_px;
             s.roi_max_fraction = roi_max_fraction;
             s.predict_motion = predict_motion;
             s.roi_quad_decimate = roi_quad_decimate;
             s.redetect_interval = redetect_interval;
             return new vsp::TagTrackerCore(s);
           }),
           py::arg("family") = "tag36h11", py::arg("quad_decimate") = 1.0f, py::arg("quad_sigma") = 0.0f,
           py::arg("threads") = 1, py::arg("refine_edges") = true, py::arg("decode_sharpening") = 0.25,
           py::arg("refine_corners") = false, py::arg("use_roi") = true, py::arg("roi_margin") = 0.3,
           py::arg("roi_min_margin_px") = 24.0, py::arg("roi_max_fraction") = 0.6, py::arg("predict_motion") = true,
           py::arg("roi_quad_decimate") = 0.0f, py::arg("redetect_interval") = 0)
      .def("process", &track, py::arg("image"))
      .def("reset", &vsp::TagTrackerCore::reset)
      .def_property_readonly("frames", &vsp::TagTrackerCore::frames)
      .def_property_readonly("roi_frames", &vsp::TagTrackerCore::roi_frames)
      .def_property_readonly("fallbacks", &vsp::TagTrackerCore::fallbacks)
      .def_property_readonly("last_roi", [](const vsp::TagTrackerCore &t) -> py::object {
        const vsp::PixelRect &r = t.last_roi();
        if (r.width == 0) return py::none();
        return py::make_tuple(r.x, r.y, r.width, r.height);
      });

  m.def("apriltag_families", &vsp::available_families);
  m.def("refine_tag_corners", &refine_corners, py::arg("image"), py::arg("corners"), py::arg("family") = "tag36h11");
  m.def("estimate_pose", &estimate_pose, py::arg("object_points"), py::arg("image_points"), py::arg("px"),
        py::arg("py"), py::arg("u0"), py::arg("v0"));
  m.def("estimate_pose_hypotheses", &estimate_pose_hypotheses, py::arg("object_points"), py::arg("image_points"),
        py::arg("px"), py::arg("py"), py::arg("u0"), py::arg("v0"));
  m.def("planar_poses", &planar_poses, py::arg("points_o"), py::arg("xy"), py::arg("step_tol"),
        py::arg("max_iterations"));
  m.def("pseudo_inverses", &pseudo_inverses, py::arg("L"));
  m.def("warp_texture_nearest", &warp_texture_nearest, py::arg("dst"), py::arg("origin"), py::arg("texture"),
        py::arg("texel_from_pixel"));
  m.def("render_supersampled", &render_supersampled, py::arg("dst"), py::arg("origin"), py::arg("supersample"),
        py::arg("background"), py::arg("layers"));
  m.def("fill_convex_polygon", &fill_convex_polygon, py::arg("dst"), py::arg("origin"), py::arg("vertices"),
        py::arg("value"));
  m.def("run_homographies", &run_homographies, py::arg("p_star"), py::arg("p"), py::arg("px"), py::arg("py"),
        py::arg("u0"), py::arg("v0"), py::arg("reference_normals"));
  m.def("estimate_homography", &estimate_homography, py::arg("p_star"), py::arg("p"), py::arg("method") = "dlt",
        py::arg("threshold") = 2.0, py::arg("max_iterations") = 2000, py::arg("confidence") = 0.999,
        py::arg("seed") = 0);
  m.def("homography_transfer_errors", &homography_transfer_errors, py::arg("G"), py::arg("p_star"), py::arg("p"));
  m.def("decompose_homography", &decompose_homography, py::arg("H"), py::arg("x_star"), py::arg("x"),
        py::arg("reference_normal") = py::none());

  m.attr("__version__") = VSP_MACRO_STRINGIFY(VSP_VERSION_INFO);
  m.attr("visp_version") = VSP_VISP_VERSION;
}

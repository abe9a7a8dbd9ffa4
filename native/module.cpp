// vsp._core: the per-pixel and geometric work of vsp on ViSP (detection, pose). No control logic here.
#include <stdexcept>

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "apriltag.hpp"
#include "arrays.hpp"
#include "pose.hpp"

namespace py = pybind11;

#define VSP_STRINGIFY(x) #x
#define VSP_MACRO_STRINGIFY(x) VSP_STRINGIFY(x)

namespace {

py::tuple detect(vsp::AprilTagDetector &self, const py::handle &image)
{
  py::buffer_info buf = vsp::require_gray_image(image, "image");
  const auto *pixels = static_cast<const unsigned char *>(buf.ptr);
  const auto height = static_cast<unsigned int>(buf.shape[0]);
  const auto width = static_cast<unsigned int>(buf.shape[1]);
  std::vector<vsp::TagDetection> found;
  {
    py::gil_scoped_release release;
    found = self.detect(pixels, height, width);
  }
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

py::array_t<double> to_numpy(const vpHomogeneousMatrix &M)
{
  py::array_t<double> out({py::ssize_t(4), py::ssize_t(4)});
  auto v = out.mutable_unchecked<2>();
  for (unsigned int i = 0; i < 4; ++i)
    for (unsigned int j = 0; j < 4; ++j)
      v(i, j) = M[i][j];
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

py::tuple estimate_pose(const py::handle &object_points, const py::handle &image_points, double px, double py_,
                        double u0, double v0)
{
  auto obj = vsp::require_points(object_points, 3, "object_points", 4);
  auto img = vsp::require_points(image_points, 2, "image_points", 4);
  if (obj.shape(0) != img.shape(0)) {
    throw py::value_error("object_points and image_points differ in length: " + std::to_string(obj.shape(0)) +
                          " vs " + std::to_string(img.shape(0)));
  }
  vsp::Intrinsics cam = intrinsics_from(px, py_, u0, v0);
  vsp::PoseResult r;
  {
    py::gil_scoped_release release;
    r = vsp::estimate_pose(obj.data(), img.data(), static_cast<size_t>(obj.shape(0)), cam);
  }
  return py::make_tuple(to_numpy(r.cMo), r.residual_px);
}

} // namespace

PYBIND11_MODULE(_core, m)
{
  m.doc() = "vsp native core: AprilTag detection and pose estimation on ViSP";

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
             vsp::DetectorSettings s;
             s.family = family;
             s.quad_decimate = quad_decimate;
             s.quad_sigma = quad_sigma;
             s.threads = threads;
             s.refine_edges = refine_edges;
             s.decode_sharpening = decode_sharpening;
             s.refine_corners = refine_corners;
             return new vsp::AprilTagDetector(s);
           }),
           py::arg("family") = "tag36h11", py::arg("quad_decimate") = 1.0f, py::arg("quad_sigma") = 0.0f,
           py::arg("threads") = 1, py::arg("refine_edges") = true, py::arg("decode_sharpening") = 0.25, py::arg("refine_corners") = false)
      .def("detect", &detect, py::arg("image"),
           "Detect tags in a 2-D uint8 C-contiguous image (not copied). Returns (ids (n,) int32, corners (n, 4, 2) "
           "float64 pixels).")
      .def_property_readonly("family", [](const vsp::AprilTagDetector &d) { return d.settings().family; })
      .def_property_readonly("quad_decimate", [](const vsp::AprilTagDetector &d) { return d.settings().quad_decimate; })
      .def_property_readonly("threads", [](const vsp::AprilTagDetector &d) { return d.settings().threads; });

  m.def("estimate_pose", &estimate_pose, py::arg("object_points"), py::arg("image_points"), py::arg("px"),
        py::arg("py"), py::arg("u0"), py::arg("v0"),
        "Pose cMo (4x4) of a known target from n >= 4 correspondences, and the RMS reprojection error in pixels.");

  m.attr("__version__") = VSP_MACRO_STRINGIFY(VSP_VERSION_INFO);
  m.attr("visp_version") = VSP_VISP_VERSION;
}

// Validation of numpy arrays crossing the Python boundary.
// Every check raises a Python exception (TypeError / ValueError) with a message naming the argument.
#pragma once

#include <cmath>
#include <string>

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

namespace vsp {

namespace py = pybind11;

// A grayscale frame: 2-D, uint8, C-contiguous, at least 1x1. Returned as the buffer itself (no copy).
inline py::buffer_info require_gray_image(const py::handle &obj, const char *name)
{
  if (!py::isinstance<py::array>(obj)) {
    throw py::type_error(std::string(name) + ": expected a numpy.ndarray of dtype uint8, got " +
                         std::string(py::str(py::type::of(obj)).cast<std::string>()));
  }
  py::array arr = py::reinterpret_borrow<py::array>(obj);
  if (!arr.dtype().is(py::dtype::of<uint8_t>())) {
    throw py::type_error(std::string(name) + ": expected dtype uint8, got " +
                         py::str(arr.dtype()).cast<std::string>());
  }
  if (arr.ndim() != 2) {
    throw py::value_error(std::string(name) + ": expected a 2-D (height, width) grayscale array, got " +
                          std::to_string(arr.ndim()) + " dimensions");
  }
  if (arr.shape(0) < 1 || arr.shape(1) < 1) {
    throw py::value_error(std::string(name) + ": image is empty (shape " + std::to_string(arr.shape(0)) + "x" +
                          std::to_string(arr.shape(1)) + ")");
  }
  if (arr.shape(0) > 100000 || arr.shape(1) > 100000) {
    throw py::value_error(std::string(name) + ": image larger than 100000 pixels on a side");
  }
  if (!(arr.flags() & py::array::c_style)) {
    throw py::value_error(std::string(name) +
                          ": expected a C-contiguous array (use numpy.ascontiguousarray); got strides " +
                          std::to_string(arr.strides(0)) + "," + std::to_string(arr.strides(1)));
  }
  return arr.request();
}

// A float64 matrix of shape (n, cols) with finite entries; converts from any real dtype (copying the small array).
inline py::array_t<double, py::array::c_style> require_points(const py::handle &obj, py::ssize_t cols,
                                                              const char *name, py::ssize_t min_rows = 0)
{
  auto type_error = [&](const std::string &what) {
    return py::type_error(std::string(name) + ": expected a real-valued array of shape (N, " + std::to_string(cols) +
                          ")" + what);
  };
  // Lists and tuples go through numpy.asarray first, so that their dtype is checked like an array's.
  py::object as_array;
  try {
    as_array = py::module_::import("numpy").attr("asarray")(obj);
  } catch (const py::error_already_set &) {
    throw type_error("");
  }
  py::dtype dt = py::reinterpret_borrow<py::array>(as_array).dtype();
  const char kind = dt.kind();
  if (kind != 'f' && kind != 'i' && kind != 'u') {
    throw type_error(", got dtype " + py::str(dt).cast<std::string>());
  }
  py::array_t<double, py::array::c_style> arr;
  try {
    arr = py::array_t<double, py::array::c_style | py::array::forcecast>::ensure(as_array);
  } catch (const py::error_already_set &) {
    arr = py::array_t<double, py::array::c_style>();
  }
  if (!arr) {
    PyErr_Clear();
    throw type_error("");
  }
  if (arr.ndim() != 2 || arr.shape(1) != cols) {
    std::string shape = "(";
    for (py::ssize_t i = 0; i < arr.ndim(); ++i) {
      shape += (i ? ", " : "") + std::to_string(arr.shape(i));
    }
    shape += ")";
    throw py::value_error(std::string(name) + ": expected shape (N, " + std::to_string(cols) + "), got " + shape);
  }
  if (arr.shape(0) < min_rows) {
    throw py::value_error(std::string(name) + ": needs at least " + std::to_string(min_rows) + " points, got " +
                          std::to_string(arr.shape(0)));
  }
  auto a = arr.unchecked<2>();
  for (py::ssize_t i = 0; i < arr.shape(0); ++i) {
    for (py::ssize_t j = 0; j < cols; ++j) {
      if (!std::isfinite(a(i, j))) {
        throw py::value_error(std::string(name) + ": entry [" + std::to_string(i) + ", " + std::to_string(j) +
                              "] is not finite");
      }
    }
  }
  return arr;
}

} // namespace vsp

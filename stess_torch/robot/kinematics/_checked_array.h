// Argument checks shared by the pybind11 extensions (_chain.cpp, _clearance.cpp): a NumPy
// array's dtype, C order and shape, with an error that names the argument.
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <stdexcept>
#include <string>
#include <vector>

namespace stess {

namespace py = pybind11;

inline std::string shape_of(const py::array& a) {
  std::string s = "(";
  for (py::ssize_t i = 0; i < a.ndim(); ++i) s += (i ? ", " : "") + std::to_string(a.shape(i));
  return s + (a.ndim() == 1 ? ",)" : ")");
}

// The data of argument `name` after checking its dtype (kind 'f' float64, 'i' int64 or 'b' bool, by
// item size), C order and shape (-1: any size; the sizes found are written back). ValueError otherwise.
template <class T>
const T* checked(const py::array& a, const char* name, char kind, std::vector<py::ssize_t>& shape,
                 const char* expected) {
  const bool c_order = (a.flags() & py::array::c_style) != 0;
  bool ok = a.dtype().kind() == kind && a.itemsize() == static_cast<py::ssize_t>(sizeof(T)) && c_order &&
            a.ndim() == static_cast<py::ssize_t>(shape.size());
  for (size_t i = 0; ok && i < shape.size(); ++i) ok = shape[i] < 0 || shape[i] == a.shape(i);
  if (!ok) {
    const char* type = kind == 'f' ? "float64" : kind == 'i' ? "int64" : "bool";
    throw std::invalid_argument(std::string("argument '") + name + "': expected a C-contiguous " + type + " array " +
                                expected + ", got " + std::string(py::str(a.dtype())) + " of shape " + shape_of(a) +
                                (c_order ? "" : " (not C-contiguous)"));
  }
  for (size_t i = 0; i < shape.size(); ++i) shape[i] = a.shape(i);
  return static_cast<const T*>(a.data());
}

}  // namespace stess

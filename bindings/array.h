// Shared helpers for the binding files: strict zero-copy array arguments.
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <string>

namespace hiroc::bind {

template <typename T>
using CArray = pybind11::array_t<T, pybind11::array::c_style>;

// Formats a flat index into `shape` as "(i, j, ...)" for error messages.
inline std::string IndexString(int64_t flat, const pybind11::array& like) {
  std::string s;
  for (int d = static_cast<int>(like.ndim()) - 1; d >= 0; --d) {
    const int64_t dim = like.shape(d);
    s = std::to_string(flat % dim) + (s.empty() ? "" : ", ") + s;
    flat /= dim;
  }
  return "(" + s + ")";
}

}  // namespace hiroc::bind

// Shared helpers for the binding files: strict zero-copy array arguments.
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <mutex>
#include <stdexcept>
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

// Holds `busy` for one call made with the GIL released; a second Python thread reaching the same
// object meanwhile gets a RuntimeError (`what`) instead of corrupting it.
class BusyGuard {
 public:
  BusyGuard(std::mutex& busy, const char* what) : lock_(busy, std::try_to_lock) {
    if (!lock_.owns_lock()) throw std::runtime_error(what);
  }

 private:
  std::unique_lock<std::mutex> lock_;
};

}  // namespace hiroc::bind

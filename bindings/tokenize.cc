// Binds cpp/tokenize. Arrays are taken without conversion (the Python wrapper checks dtype and
// layout) and the loops run with the GIL released.
#include <pybind11/stl.h>

#include <stdexcept>

#include "bindings/array.h"
#include "cpp/tokenize/action_tokenizer.h"

namespace py = pybind11;

namespace hiroc {
namespace {

using bind::CArray;
using tokenize::ActionStats;
using tokenize::ActionTokenizer;

int64_t RowsOf(const py::array& a, int dim) {
  if (a.ndim() < 1 || a.shape(a.ndim() - 1) != dim)
    throw py::value_error("last dimension must be " + std::to_string(dim));
  return a.size() / dim;
}

}  // namespace

void InitTokenize(py::module_& m) {
  m.attr("NUM_BINS") = tokenize::kNumBins;

  py::class_<ActionStats>(m, "ActionStats")
      .def(py::init<>())
      .def_readwrite("q01", &ActionStats::q01)
      .def_readwrite("q99", &ActionStats::q99)
      .def_readwrite("mean", &ActionStats::mean)
      .def_readwrite("std", &ActionStats::std)
      .def_readwrite("min", &ActionStats::min)
      .def_readwrite("max", &ActionStats::max)
      .def_readwrite("mask", &ActionStats::mask);

  m.def(
      "compute_action_stats",
      [](CArray<float> actions, std::vector<uint8_t> mask) {
        const int dim = static_cast<int>(mask.size());
        const int64_t rows = RowsOf(actions, dim);
        ActionStats stats;
        stats.mask = std::move(mask);
        int64_t bad;
        {
          py::gil_scoped_release release;
          bad = tokenize::ComputeStats(actions.data(), rows, dim, &stats);
        }
        if (bad >= 0)
          throw py::value_error("actions contain NaN or inf at index " +
                                bind::IndexString(bad, actions));
        return stats;
      },
      py::arg("actions").noconvert(), py::arg("mask"));

  py::class_<ActionTokenizer>(m, "ActionTokenizer")
      .def(py::init<ActionStats, int64_t>(), py::arg("stats"), py::arg("vocab_end"))
      .def_property_readonly("dim", &ActionTokenizer::dim)
      .def_property_readonly("vocab_end", &ActionTokenizer::vocab_end)
      .def_property_readonly("vocab_start", &ActionTokenizer::vocab_start)
      .def_property_readonly("stats", &ActionTokenizer::stats)
      .def_property_readonly("edges", [](const ActionTokenizer& t) {
        return std::vector<double>(t.edges().begin(), t.edges().end());
      })
      .def_property_readonly("centers", [](const ActionTokenizer& t) {
        return std::vector<double>(t.centers().begin(), t.centers().end());
      })
      .def(
          "encode",
          [](const ActionTokenizer& t, CArray<float> actions, CArray<int64_t> out) {
            const int64_t rows = RowsOf(actions, t.dim());
            if (out.size() != actions.size()) throw py::value_error("out has the wrong size");
            int64_t bad;
            {
              py::gil_scoped_release release;
              bad = t.Encode(actions.data(), rows, out.mutable_data());
            }
            if (bad >= 0)
              throw py::value_error("actions contain NaN or inf at index " +
                                    bind::IndexString(bad, actions));
          },
          py::arg("actions").noconvert(), py::arg("out").noconvert())
      .def(
          "decode",
          [](const ActionTokenizer& t, CArray<int64_t> tokens, CArray<float> out) {
            const int64_t rows = RowsOf(tokens, t.dim());
            if (out.size() != tokens.size()) throw py::value_error("out has the wrong size");
            int64_t bad;
            {
              py::gil_scoped_release release;
              bad = t.Decode(tokens.data(), rows, out.mutable_data());
            }
            if (bad >= 0) {
              const int64_t value = tokens.data()[bad];
              throw py::value_error("token " + std::to_string(value) + " at index " +
                                    bind::IndexString(bad, tokens) +
                                    " is outside the action vocabulary [" +
                                    std::to_string(t.vocab_start()) + ", " +
                                    std::to_string(t.vocab_end()) + ")");
            }
          },
          py::arg("tokens").noconvert(), py::arg("out").noconvert());
}

}  // namespace hiroc

// hiroc._core: the one private extension. Each subsystem registers itself (OpenSpiel's pattern);
// the public API is the Python package, which validates inputs before calling in here.
#include <pybind11/pybind11.h>

#include "cpp/common/parallel.h"

namespace py = pybind11;

namespace hiroc {
void InitTokenize(py::module_& m);
void InitRl(py::module_& m);
void InitTasks(py::module_& m);
void InitSim(py::module_& m);
void InitVec(py::module_& m);
void InitRender(py::module_& m);
}  // namespace hiroc

PYBIND11_MODULE(_core, m) {
  m.doc() = "HiRoC C++ core (private: use the hiroc package)";
  m.def("get_num_threads", &hiroc::GetNumThreads);
  m.def("set_num_threads", &hiroc::SetNumThreads, py::arg("n"));
  hiroc::InitTokenize(m);
  hiroc::InitRl(m);
  hiroc::InitTasks(m);
  hiroc::InitSim(m);
  hiroc::InitVec(m);
  hiroc::InitRender(m);
}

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
  m.def("get_num_threads", &hiroc::GetNumThreads,
        "Threads of the C++ kernels and env pools (HIROC_NUM_THREADS, else the core count).");
  m.def("set_num_threads", &hiroc::SetNumThreads, py::arg("n"),
        "Sets the threads of the C++ kernels and env pools (clamped to 1..1024). A pool made "
        "afterwards also renders on this many lanes, one private llvmpipe each (at most 8).");
  hiroc::InitTokenize(m);
  hiroc::InitRl(m);
  hiroc::InitTasks(m);
  hiroc::InitSim(m);
  hiroc::InitVec(m);
  hiroc::InitRender(m);
}

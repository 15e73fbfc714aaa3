// Binds cpp/render/media: PNG stills and captioned mp4 videos of rendered frames.
#include <memory>
#include <string>

#include "bindings/array.h"
#include "cpp/render/media.h"

namespace py = pybind11;

namespace hiroc {
namespace {

using bind::CArray;

void CheckImage(const CArray<uint8_t>& rgb) {
  if (rgb.ndim() != 3 || rgb.shape(2) != 3) {
    throw py::value_error("an image must be (height, width, 3) uint8");
  }
}

}  // namespace

void InitRender(py::module_& m) {
  m.def(
      "write_png",
      [](const std::string& path, CArray<uint8_t> rgb) {
        CheckImage(rgb);
        render::WritePng(path, rgb.data(), static_cast<int>(rgb.shape(0)),
                         static_cast<int>(rgb.shape(1)));
      },
      py::arg("path"), py::arg("rgb").noconvert());
  py::class_<render::VideoWriter>(m, "VideoWriter")
      .def(py::init<const std::string&, int, int, double>(), py::arg("path"), py::arg("height"),
           py::arg("width"), py::arg("fps"))
      .def(
          "write",
          [](render::VideoWriter& v, CArray<uint8_t> rgb, const std::string& caption) {
            CheckImage(rgb);
            if (rgb.shape(0) != v.height() || rgb.shape(1) != v.width()) {
              throw py::value_error("frame is " + std::to_string(rgb.shape(0)) + "x" +
                                    std::to_string(rgb.shape(1)) + " but the video is " +
                                    std::to_string(v.height()) + "x" + std::to_string(v.width()));
            }
            v.Write(rgb.data(), caption);
          },
          py::arg("rgb").noconvert(), py::arg("caption") = "")
      .def("close", &render::VideoWriter::Close)
      .def_property_readonly("frames", &render::VideoWriter::frames);
}

}  // namespace hiroc

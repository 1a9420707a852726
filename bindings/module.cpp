// lqtrack._runtime: a thin pybind11 layer over the C++ runtime; no logic of its own.
#include <pybind11/pybind11.h>

namespace py = pybind11;

namespace lqtrack::bindings {
void bind_small_solve(py::module_& m);
void bind_core(py::module_& m);
void bind_table(py::module_& m);
void bind_plants(py::module_& m);
void bind_runtime(py::module_& m);
void bind_urdf(py::module_& m);
void bind_io_frame(py::module_& m);
void bind_scan(py::module_& m);
}  // namespace lqtrack::bindings

PYBIND11_MODULE(_runtime, m) {
  m.doc() = "lqtrack C++ runtime (tables, controller, emulated hardware, HIL loop)";
  lqtrack::bindings::bind_small_solve(m);
  lqtrack::bindings::bind_core(m);
  lqtrack::bindings::bind_table(m);
  lqtrack::bindings::bind_plants(m);
  lqtrack::bindings::bind_runtime(m);
  lqtrack::bindings::bind_urdf(m);
  lqtrack::bindings::bind_io_frame(m);
  lqtrack::bindings::bind_scan(m);
}

// The table reader: load from a path or bytes with a TableExpect, sections as numpy arrays.
// A refused table raises lqtrack._runtime.TableLoadError (a ValueError) whose message is the
// C++ Error message and whose .status is the numeric lqtrack::Status.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cstring>
#include <string>
#include <utility>
#include <vector>

#include "lqtrack/table.hpp"

namespace py = pybind11;

namespace lqtrack::bindings {
namespace {

struct TableLoadFailure {};  // tag type for py::exception; the instance is built by hand
PyObject* g_load_error = nullptr;

[[noreturn]] void raise_load_error(const Error& err) {
  py::handle type(g_load_error);
  py::object inst = type(py::str(err.message));
  inst.attr("status") = static_cast<int>(err.status);
  PyErr_SetObject(g_load_error, inst.ptr());
  throw py::error_already_set();
}

py::object copy_array(const double* data, std::vector<py::ssize_t> shape) {
  py::array_t<double> a(shape);
  if (a.size() > 0) {
    std::memcpy(a.mutable_data(), data, static_cast<std::size_t>(a.size()) * sizeof(double));
  }
  return std::move(a);
}

std::pair<const std::uint8_t*, std::size_t> bytes_view(const py::bytes& data) {
  char* buf = nullptr;
  py::ssize_t len = 0;
  if (PYBIND11_BYTES_AS_STRING_AND_SIZE(data.ptr(), &buf, &len) != 0) throw py::error_already_set();
  return {reinterpret_cast<const std::uint8_t*>(buf), static_cast<std::size_t>(len)};
}

Table load_path(const py::object& path, const TableExpect& expect) {
  const std::string p = py::str(py::module_::import("os").attr("fspath")(path));
  Table t;
  Error err;
  if (t.load_file(p.c_str(), expect, err) != Status::kOk) raise_load_error(err);
  return t;
}

Table load_bytes(const py::bytes& data, const TableExpect& expect) {
  const auto [ptr, len] = bytes_view(data);
  Table t;
  Error err;
  if (t.load_buffer(ptr, len, expect, err) != Status::kOk) raise_load_error(err);
  return t;
}

py::ssize_t ss(std::int64_t v) { return static_cast<py::ssize_t>(v); }

}  // namespace

void bind_table(py::module_& m) {
  static py::exception<TableLoadFailure> load_error(m, "TableLoadError", PyExc_ValueError);
  g_load_error = load_error.ptr();

  py::dict codes;
  const int first = static_cast<int>(Status::kTableIo);
  const int last = static_cast<int>(Status::kTableMissingSection);
  for (int c = first; c <= last; ++c) {
    codes[py::int_(c)] = py::str(status_message(static_cast<Status>(c)));
  }
  m.attr("TABLE_STATUS_MESSAGES") = codes;

  py::class_<TableExpect>(m, "TableExpect",
                          "What the controller is configured for; 0 leaves a field unchecked.")
      .def(py::init([](int axes, int feedback, int inputs, int outputs, double period,
                       bool need_trajectory) {
             TableExpect e;
             e.axes = axes;
             e.feedback = feedback;
             e.inputs = inputs;
             e.outputs = outputs;
             e.period = period;
             e.need_trajectory = need_trajectory;
             return e;
           }),
           py::kw_only(), py::arg("axes") = 0, py::arg("feedback") = 0, py::arg("inputs") = 0,
           py::arg("outputs") = 0, py::arg("period") = 0.0, py::arg("need_trajectory") = false)
      .def_readwrite("axes", &TableExpect::axes)
      .def_readwrite("feedback", &TableExpect::feedback)
      .def_readwrite("inputs", &TableExpect::inputs)
      .def_readwrite("outputs", &TableExpect::outputs)
      .def_readwrite("period", &TableExpect::period)
      .def_readwrite("need_trajectory", &TableExpect::need_trajectory);

  py::class_<Table>(m, "Table", "A table file validated by the C++ reader (lqtrack::Table).")
      .def(py::init<>())
      .def(
          "load_file",
          [](Table& self, const py::object& path, const TableExpect& expect) {
            const std::string p = py::str(py::module_::import("os").attr("fspath")(path));
            Error err;
            if (self.load_file(p.c_str(), expect, err) != Status::kOk) raise_load_error(err);
          },
          py::arg("path"), py::arg("expect") = TableExpect{},
          "Load in place; on refusal raises TableLoadError and the table is left empty.")
      .def(
          "load_bytes",
          [](Table& self, const py::bytes& data, const TableExpect& expect) {
            const auto [ptr, len] = bytes_view(data);
            Error err;
            if (self.load_buffer(ptr, len, expect, err) != Status::kOk) raise_load_error(err);
          },
          py::arg("data"), py::arg("expect") = TableExpect{},
          "Load in place from bytes; on refusal raises TableLoadError, the table left empty.")
      .def_property_readonly("loaded", &Table::loaded)
      .def_property_readonly("law", [](const Table& t) { return std::string(law_name(t.law())); })
      .def_property_readonly("law_code", [](const Table& t) { return static_cast<int>(t.law()); })
      .def_property_readonly("axes", &Table::axes)
      .def_property_readonly("states", &Table::states)
      .def_property_readonly("feedback", &Table::feedback)
      .def_property_readonly("inputs", &Table::inputs)
      .def_property_readonly("outputs", &Table::outputs)
      .def_property_readonly("samples", &Table::samples)
      .def_property_readonly("period", &Table::period)
      .def_property_readonly("t0", &Table::t0)
      .def_property_readonly("per_sample_gains", &Table::per_sample_gains)
      .def_property_readonly("has_trajectory", &Table::has_trajectory)
      .def_property_readonly("stored_as_float32", &Table::stored_as_float32)
      .def_property_readonly("crc", &Table::crc)
      .def_property_readonly("provenance",
                             [](const Table& t) { return std::string(t.provenance()); })
      .def_property_readonly("plant_model",
                             [](const Table& t) { return std::string(t.plant_model()); })
      .def_property_readonly("model_size", &Table::model_size)
      .def_property_readonly("G", [](const Table& t) {
        const std::int64_t ng = t.per_sample_gains() ? t.samples() : 1;
        return copy_array(t.G(0), {ss(ng), t.axes(), t.inputs(), t.feedback()});
      })
      .def_property_readonly("F", [](const Table& t) {
        return copy_array(t.F(), {t.axes(), t.inputs(), t.outputs()});
      })
      .def_property_readonly("Kv", [](const Table& t) {
        return copy_array(t.Kv(), {t.axes(), t.inputs(), t.outputs()});
      })
      .def_property_readonly("r", [](const Table& t) {
        return copy_array(t.r(0), {ss(t.samples()), t.axes(), t.outputs()});
      })
      .def_property_readonly("u_ff", [](const Table& t) {
        return copy_array(t.u_ff(0), {ss(t.samples()), t.axes(), t.inputs()});
      })
      .def_property_readonly("h", [](const Table& t) {
        return copy_array(t.h(0), {ss(t.samples()), t.axes(), t.states()});
      })
      .def_property_readonly("x_opt", [](const Table& t) -> py::object {
        if (!t.has_trajectory()) return py::none();
        return copy_array(t.x_opt(0), {ss(t.samples()), t.axes(), t.states()});
      })
      .def_property_readonly("y_opt", [](const Table& t) -> py::object {
        if (!t.has_trajectory()) return py::none();
        return copy_array(t.y_opt(0), {ss(t.samples()), t.axes(), t.outputs()});
      })
      .def_property_readonly("u_opt", [](const Table& t) -> py::object {
        if (!t.has_trajectory()) return py::none();
        return copy_array(t.u_opt(0), {ss(t.samples()), t.axes(), t.inputs()});
      })
      .def_property_readonly("model", [](const Table& t) {
        return copy_array(t.model(), {t.model_size()});
      });

  m.def("load_table", &load_path, py::arg("path"), py::arg("expect") = TableExpect{},
        "Load and validate a table file with the C++ reader; raises TableLoadError.");
  m.def("load_table_bytes", &load_bytes, py::arg("data"), py::arg("expect") = TableExpect{},
        "Validate the bytes of a table file with the C++ reader; raises TableLoadError.");
}

}  // namespace lqtrack::bindings

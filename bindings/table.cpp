// The table reader (the one reader: Python's read_tables/inspect/export use it too): load from
// a path (mapped read-only by lqtrack::TableFile) or bytes with a TableExpect, sections copied
// out as float64 numpy arrays.
// A refused table raises lqtrack._runtime.TableLoadError (a ValueError) whose message is the
// C++ Error message and whose .status is the numeric lqtrack::Status.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "lqtrack/table.hpp"
#include "lqtrack/table_file.hpp"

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

// The table status names, in lqtrack::Status order from kTableIo (tests check them against
// status.hpp), so Python's TableError.status names the same check.
const char* const kTableStatusNames[] = {
    "kTableIo",          "kTableTooSmall",      "kTableTooLarge",       "kTableBadMagic",
    "kTableVersion",     "kTableIncompatibleFlags", "kTableBadHeader",  "kTableBadDtype",
    "kTableBadLaw",      "kTableDimensions",    "kTableZeroSamples",    "kTableSizeMismatch",
    "kTableTruncated",   "kTableMisaligned",    "kTableBadProvenance",  "kTableCrc",
    "kTableNonFinite",   "kTableExpectMismatch", "kTablePeriodMismatch", "kTableMissingSection"};

// A validated table and what keeps its bytes alive: the mapped file, or the Python bytes.
struct PyTable {
  std::shared_ptr<TableFile> file;
  py::object bytes;
  Table table;

  void load_path(const py::object& path, const TableExpect& expect) {
    const std::string p = py::str(py::module_::import("os").attr("fspath")(path));
    reset();
    auto f = std::make_shared<TableFile>();
    Error err;
    if (f->load(p.c_str(), expect, err) != Status::kOk) raise_load_error(err);
    file = std::move(f);
    table = file->table();
  }
  void load_bytes(const py::bytes& data, const TableExpect& expect) {
    char* buf = nullptr;
    py::ssize_t len = 0;
    if (PYBIND11_BYTES_AS_STRING_AND_SIZE(data.ptr(), &buf, &len) != 0) {
      throw py::error_already_set();
    }
    reset();
    Error err;
    Table t;
    if (t.load_buffer(reinterpret_cast<const std::uint8_t*>(buf), static_cast<std::size_t>(len),
                      expect, err) != Status::kOk) {
      raise_load_error(err);
    }
    bytes = data;  // the view points into it
    table = t;
  }
  void reset() {
    table = Table();
    file.reset();
    bytes = py::none();
  }
};

// A section as a float64 numpy array (float32 widens exactly), copied out of the view.
py::object copy_array(const TableRow& row, std::vector<py::ssize_t> shape) {
  py::array_t<double> a(shape);
  double* out = a.mutable_data();
  for (py::ssize_t i = 0; i < a.size(); ++i) out[i] = row[i];
  return std::move(a);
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
  py::dict names;
  for (int c = first; c <= last; ++c) names[py::int_(c)] = py::str(kTableStatusNames[c - first]);
  m.attr("TABLE_STATUS_NAMES") = names;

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

  py::class_<PyTable>(m, "Table", "A table file validated by the C++ reader (lqtrack::Table).")
      .def(py::init<>())
      .def(
          "load_file",
          [](PyTable& self, const py::object& path, const TableExpect& expect) {
            self.load_path(path, expect);
          },
          py::arg("path"), py::arg("expect") = TableExpect{},
          "Map and load in place; on refusal raises TableLoadError and the table is left empty.")
      .def(
          "load_bytes",
          [](PyTable& self, const py::bytes& data, const TableExpect& expect) {
            self.load_bytes(data, expect);
          },
          py::arg("data"), py::arg("expect") = TableExpect{},
          "Load in place from bytes; on refusal raises TableLoadError, the table left empty.")
      .def_property_readonly("loaded", [](const PyTable& p) { return p.table.loaded(); })
      .def_property_readonly("law", [](const PyTable& p) { return std::string(law_name(p.table.law())); })
      .def_property_readonly("law_code", [](const PyTable& p) { return static_cast<int>(p.table.law()); })
      .def_property_readonly("axes", [](const PyTable& p) { return p.table.axes(); })
      .def_property_readonly("states", [](const PyTable& p) { return p.table.states(); })
      .def_property_readonly("feedback", [](const PyTable& p) { return p.table.feedback(); })
      .def_property_readonly("inputs", [](const PyTable& p) { return p.table.inputs(); })
      .def_property_readonly("outputs", [](const PyTable& p) { return p.table.outputs(); })
      .def_property_readonly("samples", [](const PyTable& p) { return p.table.samples(); })
      .def_property_readonly("period", [](const PyTable& p) { return p.table.period(); })
      .def_property_readonly("t0", [](const PyTable& p) { return p.table.t0(); })
      .def_property_readonly("per_sample_gains", [](const PyTable& p) {
        return p.table.per_sample_gains() || p.table.gain_segment_rows() > 0;
      })
      .def_property_readonly("compact", [](const PyTable& p) { return p.table.compact(); })
      .def_property_readonly("gain_segment_start", [](const PyTable& p) -> py::object {
        if (p.table.gain_segment_rows() == 0) return py::none();
        return py::int_(p.table.gain_segment_start());
      })
      .def_property_readonly("has_trajectory", [](const PyTable& p) { return p.table.has_trajectory(); })
      .def_property_readonly("stored_as_float32", [](const PyTable& p) { return p.table.stored_as_float32(); })
      .def_property_readonly("crc", [](const PyTable& p) { return p.table.crc(); })
      .def_property_readonly("version", [](const PyTable& p) {
        return py::make_tuple(p.table.version_major(), p.table.version_minor());
      })
      .def_property_readonly("compat_flags", [](const PyTable& p) { return p.table.compat_flags(); })
      .def_property_readonly("size", [](const PyTable& p) { return p.table.size(); })
      .def_property_readonly("provenance", [](const PyTable& p) {
        const std::string_view v = p.table.provenance();
        return py::str(v.data(), v.size());  // validated UTF-8
      })
      .def_property_readonly("plant_model", [](const PyTable& p) {
        const std::string_view v = p.table.plant_model();
        return py::str(v.data(), v.size());  // validated printable ASCII
      })
      .def_property_readonly("model_size", [](const PyTable& p) { return p.table.model_size(); })
      .def_property_readonly("G", [](const PyTable& p) {
        const Table& t = p.table;
        if (t.gain_segment_rows() > 0) {  // compact: the constant part and the segment, per sample
          py::array_t<double> a({ss(t.samples()), ss(t.axes()), ss(t.inputs()), ss(t.feedback())});
          double* out = a.mutable_data();
          const std::int64_t w = std::int64_t{t.axes()} * t.inputs() * t.feedback();
          for (std::int64_t k = 0; k < t.samples(); ++k) {
            const TableRow g = t.G(k);
            for (std::int64_t i = 0; i < w; ++i) out[k * w + i] = g[i];
          }
          return py::object(std::move(a));
        }
        const std::int64_t ng = t.per_sample_gains() ? t.samples() : 1;
        return copy_array(t.G(0), {ss(ng), t.axes(), t.inputs(), t.feedback()});
      })
      .def_property_readonly("F", [](const PyTable& p) {
        const Table& t = p.table;
        return copy_array(t.F(), {t.axes(), t.inputs(), t.outputs()});
      })
      .def_property_readonly("Kv", [](const PyTable& p) {
        const Table& t = p.table;
        return copy_array(t.Kv(), {t.axes(), t.inputs(), t.outputs()});
      })
      .def_property_readonly("r", [](const PyTable& p) {
        const Table& t = p.table;
        return copy_array(t.r(0), {ss(t.samples()), t.axes(), t.outputs()});
      })
      .def_property_readonly("u_ff", [](const PyTable& p) -> py::object {
        const Table& t = p.table;
        if (!t.has_section(Table::kUff)) return py::none();  // law preview
        return copy_array(t.u_ff(0), {ss(t.samples()), t.axes(), t.inputs()});
      })
      .def_property_readonly("h", [](const PyTable& p) -> py::object {
        const Table& t = p.table;
        if (!t.has_section(Table::kH)) return py::none();
        return copy_array(t.h(0), {ss(t.samples()), t.axes(), t.states()});
      })
      .def_property_readonly("kernel", [](const PyTable& p) -> py::object {
        const Table& t = p.table;
        if (t.preview_rows() == 0) return py::none();
        return copy_array(t.kernel(0), {ss(t.preview_rows()), t.axes(), t.inputs(), t.outputs()});
      })
      .def_property_readonly("preview", [](const PyTable& p) -> py::object {
        const Table& t = p.table;
        if (t.preview_rows() == 0) return py::none();
        return py::make_tuple(t.preview_tolerance(), t.preview_window_needed(), t.preview_decay());
      })
      .def_property_readonly("x_opt", [](const PyTable& p) -> py::object {
        const Table& t = p.table;
        if (!t.has_section(Table::kX)) return py::none();
        return copy_array(t.x_opt(0), {ss(t.samples()), t.axes(), t.states()});
      })
      .def_property_readonly("y_opt", [](const PyTable& p) -> py::object {
        const Table& t = p.table;
        if (!t.has_trajectory()) return py::none();
        return copy_array(t.y_opt(0), {ss(t.samples()), t.axes(), t.outputs()});
      })
      .def_property_readonly("u_opt", [](const PyTable& p) -> py::object {
        const Table& t = p.table;
        if (!t.has_section(Table::kU)) return py::none();
        return copy_array(t.u_opt(0), {ss(t.samples()), t.axes(), t.inputs()});
      })
      .def_property_readonly("model", [](const PyTable& p) {
        const Table& t = p.table;
        return copy_array(t.model(), {t.model_size()});
      })
      .def_property_readonly("urdf_model", [](const PyTable& p) -> py::object {
        const Table& t = p.table;
        if (t.urdf_values() == 0) return py::none();
        return copy_array(t.urdf_model(), {ss(t.urdf_values())});
      })
      .def_property_readonly("est_model", [](const PyTable& p) -> py::object {
        const Table& t = p.table;
        if (!t.has_estimator()) return py::none();
        return copy_array(t.est_model(), {t.axes(), t.states() + t.outputs(), t.states() + t.inputs()});
      })
      .def_property_readonly("est_gain", [](const PyTable& p) -> py::object {
        const Table& t = p.table;
        if (!t.has_estimator()) return py::none();
        return copy_array(t.est_gain(), {t.axes(), t.states(), t.outputs()});
      })
      .def_property_readonly("est_period", [](const PyTable& p) -> py::object {
        const Table& t = p.table;
        if (!t.has_estimator()) return py::none();
        return py::float_(t.est_period());
      });

  m.def(
      "load_table",
      [](const py::object& path, const TableExpect& expect) {
        PyTable t;
        t.load_path(path, expect);
        return t;
      },
      py::arg("path"), py::arg("expect") = TableExpect{},
      "Map and validate a table file with the C++ reader; raises TableLoadError.");
  m.def(
      "load_table_bytes",
      [](const py::bytes& data, const TableExpect& expect) {
        PyTable t;
        t.load_bytes(data, expect);
        return t;
      },
      py::arg("data"), py::arg("expect") = TableExpect{},
      "Validate the bytes of a table file with the C++ reader; raises TableLoadError.");
}

}  // namespace lqtrack::bindings

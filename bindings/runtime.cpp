// The controller and the HIL loop: configure a run from a PLANT.toml path or string, step it, or
// run it whole and get the log columns as numpy arrays (moved out of C++, never copied per
// tick). Refusals raise lqtrack.errors.InputError (configuration, flags, files) or TableError
// (the table) with the runtime's message; a faulted run is not an exception (the log shows the
// fault) unless run(raise_on_fault=True), which raises RuntimeFault.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "lqtrack/config.hpp"
#include "lqtrack/hil.hpp"
#include "lqtrack/run_log.hpp"

namespace py = pybind11;

namespace lqtrack::bindings {
namespace {

[[noreturn]] void raise(const char* cls, const char* message, Status status) {
  py::object type = py::module_::import("lqtrack.errors").attr(cls);
  py::object inst = type(py::str(message));
  inst.attr("status") = static_cast<int>(status);
  PyErr_SetObject(type.ptr(), inst.ptr());
  throw py::error_already_set();
}

[[noreturn]] void raise_error(const Error& err) {
  const int s = static_cast<int>(err.status);
  raise(s >= 100 && s < 200 ? "TableError" : "InputError", err.message, err.status);
}

std::string fspath(const py::object& p) {
  return py::str(py::module_::import("os").attr("fspath")(p));
}

class Hil {
 public:
  Hil(const py::object& tables, const std::optional<py::object>& plant,
      const std::optional<std::string>& plant_text, const std::string& name,
      const std::optional<py::object>& reference)
      : cfg_(std::make_unique<RunConfig>()), hil_(std::make_unique<HilRun>()) {
    Error err;
    if (plant.has_value() == plant_text.has_value()) {
      err.set(Status::kUsage, "Hil: give exactly one of plant (a PLANT.toml path) or plant_text");
      raise_error(err);
    }
    if (plant) {
      const std::string path = fspath(*plant);
      if (load_config_file(path.c_str(), *cfg_, err) != Status::kOk) raise_error(err);
    } else if (load_config_text(plant_text->data(), plant_text->size(), name.c_str(), *cfg_, err) !=
               Status::kOk) {
      raise_error(err);
    }
    const std::string tpath = fspath(tables);
    const std::string rpath = reference ? fspath(*reference) : std::string();
    if (reference) hil_->set_reference(rpath.c_str());
    if (hil_->setup(*cfg_, tpath.c_str(), err) != Status::kOk) raise_error(err);
  }

  void step(std::int64_t n) {
    py::gil_scoped_release release;
    for (std::int64_t i = 0; i < n; ++i) hil_->step();
  }

  void step_controller(std::int64_t n) {
    py::gil_scoped_release release;
    for (std::int64_t i = 0; i < n; ++i) hil_->controller_tick();
  }

  py::array_t<double> row() const {
    const int n = hil_->layout().columns();
    py::array_t<double> a(n);
    std::copy(hil_->row(), hil_->row() + n, a.mutable_data());
    return a;
  }

  std::vector<std::string> columns() const {
    std::vector<std::string> names;
    for (int c = 0; c < hil_->layout().columns(); ++c) names.push_back(hil_->layout().name(c));
    return names;
  }

  py::dict run(const std::optional<double>& duration, const std::optional<std::int64_t>& ticks,
               const std::optional<py::object>& log, double stats_interval, bool realtime,
               bool raise_on_fault) {
    Error err;
    HilOptions o;
    if (duration && ticks) {
      err.set(Status::kUsage, "run: give duration or ticks, not both");
      raise_error(err);
    }
    if (duration && hil_->ticks_for(*duration, o.ticks, err) != Status::kOk) raise_error(err);
    if (ticks) {
      if (*ticks < 1) {
        err.set(Status::kUsage, "run: ticks = %lld, expected >= 1", static_cast<long long>(*ticks));
        raise_error(err);
      }
      o.ticks = *ticks;
    }
    const std::int64_t capacity = o.ticks < 0 ? hil_->table().samples() : o.ticks;
    o.realtime = realtime;
    o.stats_interval = stats_interval;
    MemoryLog memory(hil_->layout(), capacity);
    CsvLog csv;
    const std::string log_path = log ? fspath(*log) : std::string();
    if (log && csv.open(log_path.c_str(), hil_->layout(), err) != Status::kOk) raise_error(err);
    TeeLog tee(&memory, log ? &csv : nullptr);
    HilResult res;
    Status st;
    {
      py::gil_scoped_release release;
      st = hil_->run(o, &tee, res, err);
      if (st == Status::kOk && log) st = csv.commit(err);
    }
    if (st != Status::kOk) raise_error(err);
    result_ = res;
    if (raise_on_fault && res.status.fault != Status::kOk) {
      raise("RuntimeFault", res.fault, res.status.fault);
    }
    py::dict out;
    const auto rows = static_cast<py::ssize_t>(memory.rows());
    for (int c = 0; c < hil_->layout().columns(); ++c) {
      auto* v = new std::vector<double>(std::move(memory.column(c)));
      py::capsule owner(v, [](void* p) { delete static_cast<std::vector<double>*>(p); });
      out[py::str(hil_->layout().name(c))] = py::array_t<double>({rows}, {sizeof(double)}, v->data(), owner);
    }
    return out;
  }

  py::dict status() const {
    const ControllerStatus& s = hil_->controller().status();
    py::dict d;
    d["tick"] = s.tick;
    d["t"] = s.t;
    d["fault"] = static_cast<int>(s.fault);
    d["fault_name"] = status_message(s.fault);
    d["reaction"] = reaction_name(s.reaction);
    d["fault_tick"] = s.fault_tick;
    d["fault_t"] = s.fault_t;
    d["fault_channel"] = s.fault_channel;
    d["fault_value"] = s.fault_value;
    d["stale_total"] = s.stale_total;
    d["zeroed_outputs"] = s.zeroed_outputs;
    d["saturated"] = s.saturated;
    d["beyond_table"] = s.beyond_table;
    return d;
  }

  py::object fault() const {
    if (!hil_->controller().faulted()) return py::none();
    char buf[400];
    hil_->controller().describe_fault(buf, sizeof buf);
    return py::str(buf);
  }

  py::dict realtime() const {
    py::dict d;
    d["ticks"] = result_.ticks;
    d["missed_deadlines"] = result_.realtime.missed;
    d["jitter_median_s"] = result_.realtime.jitter_median;
    d["jitter_max_s"] = result_.realtime.jitter_max;
    d["wall_seconds"] = result_.wall_seconds;
    return d;
  }

  HilRun& hil() { return *hil_; }

 private:
  std::unique_ptr<RunConfig> cfg_;
  std::unique_ptr<HilRun> hil_;
  HilResult result_;
};

}  // namespace

void bind_runtime(py::module_& m) {
  py::class_<Hil>(m, "Hil",
                  "A hardware-in-the-loop run: the compiled controller on a table against the\n"
                  "emulated plant and I/O card of a PLANT.toml (docs/runtime-config.md).")
      .def(py::init<const py::object&, const std::optional<py::object>&,
                    const std::optional<std::string>&, const std::string&,
                    const std::optional<py::object>&>(),
           py::arg("tables"), py::arg("plant") = py::none(), py::kw_only(),
           py::arg("plant_text") = py::none(), py::arg("name") = "<plant_text>",
           py::arg("reference") = py::none(),
           "reference: preview tables only, a reference stream file (docs/runtime-config.md) read\n"
           "instead of the table's r; the run then lasts until its 'end' line.")
      .def("step", &Hil::step, py::arg("n") = 1, "Run n lockstep ticks without logging.")
      .def("step_controller", &Hil::step_controller, py::arg("n") = 1,
           "Run n controller ticks alone: the card is not resampled and the plant does not\n"
           "move (for timing the tick; the log row is not updated).")
      .def_property_readonly("row", &Hil::row, "Log row of the last tick (see columns).")
      .def_property_readonly("columns", &Hil::columns, "Log column names (docs/runtime-config.md).")
      .def("run", &Hil::run, py::kw_only(), py::arg("duration") = py::none(),
           py::arg("ticks") = py::none(), py::arg("log") = py::none(),
           py::arg("stats_interval") = 0.0, py::arg("realtime") = false,
           py::arg("raise_on_fault") = false,
           "Run from the current tick (default: the table's rows; duration in seconds) and return\n"
           "the log as {column: numpy array}; with log=PATH also write the CSV the executable\n"
           "writes, byte for byte.")
      .def_property_readonly("status", &Hil::status)
      .def_property_readonly("fault", &Hil::fault,
                             "'fault at tick K (t = ... s): ...' after a fault, else None.")
      .def_property_readonly("realtime", &Hil::realtime, "Timing of the last run().")
      .def_property_readonly("tick", [](Hil& h) { return h.hil().tick(); })
      .def_property_readonly("period", [](Hil& h) { return h.hil().table().period(); })
      .def_property_readonly("t0", [](Hil& h) { return h.hil().table().t0(); })
      .def_property_readonly("samples", [](Hil& h) { return h.hil().table().samples(); })
      .def_property_readonly("post_fault_ticks", [](Hil& h) { return h.hil().post_fault_ticks(); })
      .def_property_readonly("reference_error", [](Hil& h) { return std::string(h.hil().reference_error()); },
                             "The streamed reference's first error (line and reason), or ''.");
}

}  // namespace lqtrack::bindings

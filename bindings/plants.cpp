// The emulated hardware (plants, I/O card, noise generator) for Python: constructors from a dict
// and/or keyword arguments filling the C++ parameter structs, numpy in and out, and whole runs
// (simulate, EmulatedIo.run) looped in C++. The keys, their defaults and their shapes are the
// PLANT.toml schema's (plant_schema.hpp, exposed as plant_schema()); the values are checked by
// the plants' and the card's configure(). Configuration errors arrive as ValueError carrying the
// runtime's message.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <memory>
#include <set>
#include <stdexcept>
#include <string>

#include "lqtrack/arm_plant.hpp"
#include "lqtrack/config.hpp"
#include "lqtrack/emulated_io.hpp"
#include "lqtrack/hydraulic_plant.hpp"
#include "lqtrack/io.hpp"
#include "lqtrack/linear_plant.hpp"
#include "lqtrack/plant.hpp"
#include "lqtrack/plant_schema.hpp"
#include "lqtrack/rng.hpp"

namespace py = pybind11;

namespace lqtrack::bindings {

namespace {

using Array = py::array_t<double, py::array::c_style | py::array::forcecast>;

const char* const kTypeNames[] = {"string", "integer", "number", "boolean", "matrix", "tables"};
const char* const kShapeNames[] = {"one",      "per_axis", "per_input", "per_output", "per_joint",
                                   "pair",     "state",    "matrix",    "events",     "joints",
                                   "values"};

std::vector<std::string> words(const char* list) {
  std::vector<std::string> out;
  for (const char* p = list; *p;) {
    const char* e = std::strchr(p, ' ');
    if (e == nullptr) e = p + std::strlen(p);
    out.emplace_back(p, e);
    p = *e ? e + 1 : e;
  }
  return out;
}

// The default in Python: a number, an int, a bool, a string, or None (none, or set elsewhere).
py::object schema_default(const SchemaKey& k) {
  const std::string t = k.default_text;
  switch (k.type) {
    case KeyType::kBoolean: return py::bool_(t == "true");
    case KeyType::kString:
      if (t.size() >= 4 && t[0] == '`' && t[1] == '"') return py::str(t.substr(2, t.size() - 4));
      return py::none();
    case KeyType::kInteger:
      if (std::isnan(k.default_value)) return py::none();
      return py::int_(static_cast<long long>(k.default_value));
    case KeyType::kNumber:
      if (std::isnan(k.default_value)) return py::none();
      return py::float_(k.default_value);
    default: return py::none();
  }
}

py::list schema_rows() {
  std::size_t n = 0;
  const SchemaKey* rows = plant_schema(n);
  py::list out;
  for (std::size_t i = 0; i < n; ++i) {
    const SchemaKey& k = rows[i];
    py::dict d;
    d["section"] = k.section;
    d["name"] = k.name;
    d["kinds"] = words(k.kinds);
    d["type"] = kTypeNames[static_cast<int>(k.type)];
    d["shape"] = kShapeNames[static_cast<int>(k.shape)];
    d["lo"] = k.lo;
    d["hi"] = k.hi;
    d["lo_open"] = k.lo_open;
    d["hi_open"] = k.hi_open;
    d["allow_inf"] = k.allow_inf;
    d["required"] = k.required;
    d["default"] = schema_default(k);
    d["default_text"] = k.default_text;
    d["choices"] = words(k.choices);
    d["expected"] = k.expected;
    d["unit"] = k.unit;
    d["doc"] = k.doc;
    out.append(d);
  }
  return out;
}

// The [plant] keys of kind m that a plant object takes (less `skip`), plus T and t0, which the
// HIL loop takes from the table.
std::set<std::string> plant_keys(PlantModel m, std::initializer_list<const char*> skip) {
  std::size_t n = 0;
  const SchemaKey* rows = plant_schema(n);
  std::set<std::string> out = {"T", "t0"};
  for (std::size_t i = 0; i < n; ++i) {
    if (std::strcmp(rows[i].section, "plant") != 0 || !schema_key_for(rows[i], m)) continue;
    bool skipped = false;
    for (const char* s : skip) skipped = skipped || std::strcmp(s, rows[i].name) == 0;
    if (!skipped) out.insert(rows[i].name);
  }
  return out;
}

// The [card] keys the card object takes: the HIL loop's stalls are not the card's.
std::set<std::string> card_keys() {
  std::size_t n = 0;
  const SchemaKey* rows = plant_schema(n);
  std::set<std::string> out;
  for (std::size_t i = 0; i < n; ++i) {
    if (std::strcmp(rows[i].section, "card") == 0 && std::strcmp(rows[i].name, "stall") != 0) {
      out.insert(rows[i].name);
    }
  }
  return out;
}

// A number key's value, or its schema default.
double schema_number(const py::dict& d, const char* section, const char* key) {
  const SchemaKey* k = schema_key(section, key);
  return d.contains(key) ? d[key].cast<double>() : k->default_value;
}

// Parameters from an optional positional dict plus keyword arguments (keywords win); any key
// outside `allowed` is refused.
py::dict gather(const char* cls, const py::args& args, const py::kwargs& kw,
                const std::set<std::string>& allowed) {
  if (args.size() > 1 || (args.size() == 1 && !py::isinstance<py::dict>(args[0]))) {
    throw py::type_error(std::string(cls) + ": expected one dict of parameters and/or keyword arguments");
  }
  py::dict d;
  if (args.size() == 1) {
    for (auto item : args[0].cast<py::dict>()) d[item.first] = item.second;
  }
  for (auto item : kw) d[item.first] = item.second;
  for (auto item : d) {
    const std::string key = py::str(item.first);
    if (!allowed.count(key)) {
      std::string keys;
      for (const auto& k : allowed) keys += (keys.empty() ? "" : ", ") + k;
      throw py::value_error(std::string(cls) + ": unknown parameter '" + key + "', expected one of " + keys);
    }
  }
  return d;
}

double as_double(const py::dict& d, const char* key, double fallback) {
  return d.contains(key) ? d[key].cast<double>() : fallback;
}

// A per-joint (or per-channel) value: a scalar for every one, or a sequence of `count` values;
// set(i, value) stores element i.
template <class Set>
void per_item(const py::dict& d, const char* cls, const char* key, int count, const char* what, Set set) {
  if (!d.contains(key)) return;
  py::object v = d[key];
  if (py::isinstance<py::float_>(v) || py::isinstance<py::int_>(v)) {
    for (int j = 0; j < count; ++j) set(j, v.cast<double>());
    return;
  }
  Array a = v.cast<Array>();
  if (a.ndim() != 1 || a.shape(0) != count) {
    throw py::value_error(std::string(cls) + ": " + key + " must be a number or " + std::to_string(count) +
                          " values (one per " + what + ")");
  }
  for (int j = 0; j < count; ++j) set(j, a.at(j));
}

void fixed_vector(const py::dict& d, const char* cls, const char* key, int count, double* out) {
  if (!d.contains(key)) return;
  py::object v = d[key];
  if ((py::isinstance<py::float_>(v) || py::isinstance<py::int_>(v))) {
    for (int i = 0; i < count; ++i) out[i] = v.cast<double>();
    return;
  }
  Array a = v.cast<Array>();
  if (a.ndim() != 1 || a.shape(0) != count) {
    throw py::value_error(std::string(cls) + ": " + key + " must be a number or " + std::to_string(count) +
                          " values");
  }
  for (int i = 0; i < count; ++i) out[i] = a.at(i);
}

SenseMode as_sense(const py::dict& d, const char* cls) {
  if (!d.contains("sense")) return SenseMode::kOutputs;
  const std::string s = d["sense"].cast<std::string>();
  if (s == "outputs") return SenseMode::kOutputs;
  if (s == "state") return SenseMode::kState;
  throw py::value_error(std::string(cls) + ": sense = '" + s + "', expected 'outputs' or 'state'");
}

void throw_if(Status s, const Error& err) {
  if (s != Status::kOk) throw py::value_error(err.message);
}

Array vector_out(const double* v, int n) {
  Array a(n);
  std::copy(v, v + n, a.mutable_data());
  return a;
}

Array read_input(const Array& u, int n, const char* what) {
  if (u.ndim() != 1 || u.shape(0) != n) {
    throw py::value_error(std::string(what) + ": expected " + std::to_string(n) + " values, got an array of " +
                          std::to_string(u.size()) + " in " + std::to_string(u.ndim()) + " dimension(s)");
  }
  return u;
}

Array read_sequence(const Array& u, int n, const char* what) {
  if (u.ndim() != 2 || u.shape(1) != n) {
    throw py::value_error(std::string(what) + ": expected an array of shape (N, " + std::to_string(n) + ")");
  }
  return u;
}

// Rows k = 0..N-1: time, sensors and true outputs at t0 + k T (before u_k is applied, as the I/O
// card sees the plant), then one step with u_k held.
py::dict simulate(Plant& plant, const Array& u_in) {
  const Array u = read_sequence(u_in, plant.inputs(), "simulate(u_sequence)");
  const py::ssize_t N = u.shape(0);
  const int ns = plant.sensors(), no = plant.outputs(), ni = plant.inputs();
  Array t(N), y({N, static_cast<py::ssize_t>(ns)}), yt({N, static_cast<py::ssize_t>(no)});
  double* tp = t.mutable_data();
  double* yp = y.mutable_data();
  double* ytp = yt.mutable_data();
  const double* up = u.data();
  {
    py::gil_scoped_release release;
    for (py::ssize_t k = 0; k < N; ++k) {
      tp[k] = plant.time();
      plant.sense(yp + k * ns);
      plant.true_outputs(ytp + k * no);
      plant.step(up + k * ni);
    }
  }
  py::dict out;
  out["t"] = t;
  out["y"] = y;
  out["ytrue"] = yt;
  return out;
}

template <class P, class PyClass>
void common_plant_methods(PyClass& c) {
  c.def_property_readonly("n_inputs", &P::inputs)
      .def_property_readonly("n_sensors", &P::sensors)
      .def_property_readonly("n_outputs", &P::outputs)
      .def_property_readonly("time", &P::time, "t0 + k T from the integer step count k")
      .def_property_readonly("steps", &P::steps)
      .def("reset", &P::reset, "Back to the initial state and step 0.")
      .def(
          "step",
          [](P& p, const Array& u) {
            const Array v = read_input(u, p.inputs(), "step(u)");
            p.step(v.data());
            Array y(p.sensors());
            p.sense(y.mutable_data());
            return y;
          },
          py::arg("u"), "Advance one period with u held; returns the new sensor values.")
      .def(
          "sense",
          [](const P& p) {
            Array y(p.sensors());
            p.sense(y.mutable_data());
            return y;
          },
          "What the sensors see now (before the I/O card).")
      .def(
          "outputs",
          [](const P& p) {
            Array y(p.outputs());
            p.true_outputs(y.mutable_data());
            return y;
          },
          "The true outputs now.")
      .def(
          "simulate", [](P& p, const Array& u) { return simulate(p, u); }, py::arg("u_sequence"),
          "Run len(u_sequence) steps in C++; returns {'t' (N,), 'y' (N, sensors), 'ytrue' (N, outputs)}, "
          "row k sampled at t0 + k T before u_k is applied.");
}

py::tuple axis_matrices(const LtiAxisParams& a) {
  Array A({a.n, a.n}), B({a.n, a.m}), D({a.p, a.n});
  for (int r = 0; r < a.n; ++r) {
    for (int c = 0; c < a.n; ++c) A.mutable_at(r, c) = a.A[r][c];
    for (int c = 0; c < a.m; ++c) B.mutable_at(r, c) = a.B[r][c];
  }
  for (int r = 0; r < a.p; ++r) {
    for (int c = 0; c < a.n; ++c) D.mutable_at(r, c) = a.D[r][c];
  }
  return py::make_tuple(A, B, D);
}

py::tuple transitions(const LinearPlant& p) {
  const int J = p.axes(), n = p.states(), m = p.inputs() / J;
  Array Ad({J, n, n}), Bd({J, n, m});
  for (int j = 0; j < J; ++j) {
    for (int r = 0; r < n; ++r) {
      for (int c = 0; c < n; ++c) Ad.mutable_at(j, r, c) = p.Ad(j)[r][c];
      for (int c = 0; c < m; ++c) Bd.mutable_at(j, r, c) = p.Bd(j)[r][c];
    }
  }
  return py::make_tuple(Ad, Bd);
}

Array linear_state(const LinearPlant& p) {
  const int J = p.axes(), n = p.states();
  Array x({J, n});
  for (int j = 0; j < J; ++j) {
    for (int i = 0; i < n; ++i) x.mutable_at(j, i) = p.state(j)[i];
  }
  return x;
}

// A, B, D of shape (n, n) for every axis or (J, n, n) per axis.
void fill_matrix(const py::dict& d, const char* key, int J, int rows, int cols, bool required,
                 LinearPlantParams& lp, double* (*elem)(LtiAxisParams&, int, int)) {
  if (!d.contains(key)) {
    if (required) throw py::value_error(std::string("LinearPlant: missing parameter '") + key + "'");
    return;
  }
  const Array a = d[key].cast<Array>();
  const bool per_axis = a.ndim() == 3;
  if (!((a.ndim() == 2 && a.shape(0) == rows && a.shape(1) == cols) ||
        (per_axis && a.shape(0) == J && a.shape(1) == rows && a.shape(2) == cols))) {
    throw py::value_error(std::string("LinearPlant: ") + key + " must have shape (" + std::to_string(rows) +
                          ", " + std::to_string(cols) + ") or (axes, " + std::to_string(rows) + ", " +
                          std::to_string(cols) + ")");
  }
  for (int j = 0; j < J; ++j) {
    for (int r = 0; r < rows; ++r) {
      for (int c = 0; c < cols; ++c) {
        *elem(lp.axis[j], r, c) = per_axis ? a.at(j, r, c) : a.at(r, c);
      }
    }
  }
}

LinearPlantParams linear_params(const py::dict& d) {
  LinearPlantParams lp;
  lp.axes = d.contains("axes") ? d["axes"].cast<int>() : 1;
  if (lp.axes < 1 || lp.axes > kMaxAxes) {
    throw py::value_error("LinearPlant: axes = " + std::to_string(lp.axes) + ", expected 1.." +
                          std::to_string(kMaxAxes));
  }
  if (!d.contains("A") || !d.contains("B") || !d.contains("D")) {
    throw py::value_error("LinearPlant: A, B and D are required");
  }
  const Array A = d["A"].cast<Array>(), B = d["B"].cast<Array>(), D = d["D"].cast<Array>();
  const int n = static_cast<int>(A.shape(A.ndim() - 1));
  const int m = static_cast<int>(B.shape(B.ndim() - 1));
  const int p = static_cast<int>(D.shape(D.ndim() - 2));
  if (n < 1 || n > kMaxStates || m < 1 || m > kMaxInputs || p < 1 || p > kMaxOutputs) {
    throw py::value_error("LinearPlant: n, m, p = " + std::to_string(n) + ", " + std::to_string(m) + ", " +
                          std::to_string(p) + ", expected at most " + std::to_string(kMaxStates) + ", " +
                          std::to_string(kMaxInputs) + ", " + std::to_string(kMaxOutputs));
  }
  for (int j = 0; j < lp.axes; ++j) {
    lp.axis[j].n = n;
    lp.axis[j].m = m;
    lp.axis[j].p = p;
  }
  fill_matrix(d, "A", lp.axes, n, n, true, lp, [](LtiAxisParams& a, int r, int c) { return &a.A[r][c]; });
  fill_matrix(d, "B", lp.axes, n, m, true, lp, [](LtiAxisParams& a, int r, int c) { return &a.B[r][c]; });
  fill_matrix(d, "D", lp.axes, p, n, true, lp, [](LtiAxisParams& a, int r, int c) { return &a.D[r][c]; });
  if (d.contains("x0")) {
    const Array x0 = d["x0"].cast<Array>();
    const bool per_axis = x0.ndim() == 2;
    if (!((x0.ndim() == 1 && x0.shape(0) == n) || (per_axis && x0.shape(0) == lp.axes && x0.shape(1) == n))) {
      throw py::value_error("LinearPlant: x0 must have shape (n,) or (axes, n)");
    }
    for (int j = 0; j < lp.axes; ++j) {
      for (int i = 0; i < n; ++i) lp.axis[j].x0[i] = per_axis ? x0.at(j, i) : x0.at(i);
    }
  }
  lp.T = as_double(d, "T", lp.T);
  lp.t0 = as_double(d, "t0", lp.t0);
  lp.sense = as_sense(d, "LinearPlant");
  return lp;
}

HydraulicParams hydraulic_params(const py::dict& d) {
  const char* cls = "HydraulicPlant";
  HydraulicParams hp;
  hp.joints = d.contains("axes") ? d["axes"].cast<int>() : 1;
  if (hp.joints < 1 || hp.joints > kMaxAxes) {
    throw py::value_error("HydraulicPlant: axes = " + std::to_string(hp.joints) + ", expected 1.." +
                          std::to_string(kMaxAxes));
  }
  auto joint = [&](const char* key, double HydraulicJointParams::*field) {
    const double dflt = schema_key("plant", key)->default_value;
    for (int j = 0; j < hp.joints; ++j) hp.joint[j].*field = dflt;
    per_item(d, cls, key, hp.joints, "joint", [&](int j, double v) { hp.joint[j].*field = v; });
  };
  joint("omega_h", &HydraulicJointParams::omega_h);
  joint("zeta", &HydraulicJointParams::zeta);
  joint("K", &HydraulicJointParams::K);
  joint("v_max", &HydraulicJointParams::v_max);
  joint("asymmetry", &HydraulicJointParams::asymmetry);
  joint("friction", &HydraulicJointParams::friction);
  joint("friction_velocity", &HydraulicJointParams::friction_velocity);
  joint("omega_2", &HydraulicJointParams::omega_2);
  joint("zeta_2", &HydraulicJointParams::zeta_2);
  for (int j = 0; j < hp.joints; ++j) hp.joint[j].dead_time = 0;
  per_item(d, cls, "dead_time", hp.joints, "joint",
           [&](int j, double v) {
             if (!(v >= 0.0 && v <= kMaxDeadTime && v == std::floor(v))) {
               throw py::value_error("HydraulicPlant: dead_time must be an integer 0.." +
                                     std::to_string(kMaxDeadTime) + " (ticks)");
             }
             hp.joint[j].dead_time = static_cast<int>(v);
           });
  if (d.contains("x0")) {
    const Array z0 = d["x0"].cast<Array>();
    const bool per = z0.ndim() == 2;
    if (!((z0.ndim() == 1 && z0.shape(0) == 3) || (per && z0.shape(0) == hp.joints && z0.shape(1) == 3))) {
      throw py::value_error("HydraulicPlant: x0 must have shape (3,) or (axes, 3)");
    }
    for (int j = 0; j < hp.joints; ++j) {
      for (int i = 0; i < 3; ++i) hp.joint[j].z0[i] = per ? z0.at(j, i) : z0.at(i);
    }
  }
  hp.T = as_double(d, "T", hp.T);
  hp.t0 = as_double(d, "t0", hp.t0);
  hp.sense = as_sense(d, cls);
  return hp;
}

ArmParams arm_model_params(const py::dict& d, const char* cls) {
  ArmParams a;
  a.l1 = schema_number(d, "plant", "l1");
  a.l2 = schema_number(d, "plant", "l2");
  a.m1 = schema_number(d, "plant", "m1");
  a.m2 = schema_number(d, "plant", "m2");
  a.lc1 = schema_number(d, "plant", "lc1");
  a.lc2 = schema_number(d, "plant", "lc2");
  a.I1 = schema_number(d, "plant", "I1");
  a.I2 = schema_number(d, "plant", "I2");
  a.g = schema_number(d, "plant", "g");
  a.payload = schema_number(d, "plant", "payload");
  a.coulomb_velocity = schema_number(d, "plant", "coulomb_velocity");
  fixed_vector(d, cls, "viscous", 2, a.viscous);
  fixed_vector(d, cls, "coulomb", 2, a.coulomb);
  return a;
}

const std::set<std::string> kArmModelKeys = {"l1", "l2", "m1", "m2", "lc1", "lc2", "I1", "I2", "g",
                                             "payload", "coulomb_velocity", "viscous", "coulomb"};

ArmPlantParams arm_params(const py::dict& d) {
  const char* cls = "ArmPlant";
  ArmPlantParams p;
  p.arm = arm_model_params(d, cls);
  fixed_vector(d, cls, "tau_max", 2, p.tau_max);
  fixed_vector(d, cls, "q0", 2, p.q0);
  fixed_vector(d, cls, "qd0", 2, p.qd0);
  p.T = as_double(d, "T", p.T);
  p.t0 = as_double(d, "t0", p.t0);
  p.sub_rate = schema_number(d, "plant", "sub_rate");
  return p;
}

Vec2 vec2(const Array& a, const char* what) {
  const Array v = read_input(a, 2, what);
  return Vec2(v.at(0), v.at(1));
}

IoParams io_params(const py::dict& d, int nin, int nout) {
  IoParams p;
  const char* cls = "EmulatedIo";
  auto input = [&](const char* key, double InputChannelParams::*field) {
    per_item(d, cls, key, nin, "input channel", [&](int i, double v) { p.in[i].*field = v; });
  };
  input("adc_quantum", &InputChannelParams::quantum);
  input("noise_std", &InputChannelParams::noise_std);
  input("adc_min", &InputChannelParams::min);
  input("adc_max", &InputChannelParams::max);
  per_item(d, cls, "dac_min", nout, "output channel", [&](int i, double v) { p.out[i].min = v; });
  per_item(d, cls, "dac_max", nout, "output channel", [&](int i, double v) { p.out[i].max = v; });
  per_item(d, cls, "dac_bits", nout, "output channel", [&](int i, double v) {
    p.out[i].bits = static_cast<int>(v);
    if (p.out[i].bits != v) throw py::value_error("EmulatedIo: dac_bits must be integers");
  });
  if (d.contains("seed")) p.seed = d["seed"].cast<std::uint64_t>();
  if (d.contains("fault")) {
    const py::list events = d["fault"].cast<py::list>();
    if (events.size() > static_cast<std::size_t>(kMaxFaultEvents)) {
      throw py::value_error("EmulatedIo: " + std::to_string(events.size()) + " fault events, at most " +
                            std::to_string(kMaxFaultEvents));
    }
    p.faults = static_cast<int>(events.size());
    const std::set<std::string> keys = {"tick", "ticks", "channel", "kind", "value"};
    for (int e = 0; e < p.faults; ++e) {
      const py::dict ev = events[e].cast<py::dict>();
      for (auto item : ev) {
        if (!keys.count(py::str(item.first))) {
          throw py::value_error("EmulatedIo: fault[" + std::to_string(e) + "]: unknown key '" +
                                std::string(py::str(item.first)) +
                                "', expected tick, ticks, channel, kind, value");
        }
      }
      FaultEvent& f = p.fault[e];
      f.first_tick = ev.contains("tick") ? ev["tick"].cast<std::int64_t>() : 0;
      f.ticks = ev.contains("ticks") ? ev["ticks"].cast<std::int64_t>() : 1;
      if (ev.contains("channel") && !(py::isinstance<py::str>(ev["channel"]) &&
                                      ev["channel"].cast<std::string>() == "all")) {
        f.channel = ev["channel"].cast<int>();
      }
      const std::string kind = ev.contains("kind") ? ev["kind"].cast<std::string>() : "";
      if (!parse_fault_kind(kind.c_str(), f.kind)) {
        throw py::value_error("EmulatedIo: fault[" + std::to_string(e) + "].kind = '" + kind +
                              "', expected nan, inf, -inf, value, offset or stale");
      }
      f.value = ev.contains("value") ? ev["value"].cast<double>() : 0.0;
    }
  }
  return p;
}

}  // namespace

void bind_plants(py::module_& m) {
  // Base classes, registered once here so other bindings can accept Plant& / IoCard&.
  if (!py::detail::get_type_info(typeid(Plant))) py::class_<Plant>(m, "Plant");
  if (!py::detail::get_type_info(typeid(IoCard))) py::class_<IoCard>(m, "IoCard");

  m.def(
      "single_integrator_axis", [](double K) { return axis_matrices(single_integrator_axis(K)); },
      py::arg("K") = 1.0, "(A, B, D) of z1' = K v (39), as the C++ factory builds them.");
  m.def(
      "double_integrator_axis", []() { return axis_matrices(double_integrator_axis()); },
      "(A, B, D) of the double integrator (3)-(4).");
  m.def(
      "hydraulic_axis",
      [](double omega_h, double zeta, double K) { return axis_matrices(hydraulic_axis(omega_h, zeta, K)); },
      py::arg("omega_h"), py::arg("zeta"), py::arg("K"), "(A, B, D) of the hydraulic joint (7)-(9).");

  m.def("plant_schema", &schema_rows,
        "Every PLANT.toml key as a dict: section, name, kinds, type, shape, lo, hi, lo_open, hi_open, "
        "allow_inf, required, default, default_text, choices, expected, unit, doc.");
  m.def(
      "plant_model_text",
      [](const std::string& text, const std::string& name) {
        auto cfg = std::make_unique<RunConfig>();
        Error err;
        throw_if(load_config_text(text.data(), text.size(), name.c_str(), *cfg, err), err);
        return cfg->plant_model;
      },
      py::arg("plant_toml"), py::arg("name") = "plant.toml",
      "The canonical plant-model text of a PLANT.toml's plant (what check_table compares).");

  const std::set<std::string> linear_keys = plant_keys(PlantModel::kLti, {"kind", "model_mismatch"});
  py::class_<LinearPlant, Plant> lin(m, "LinearPlant",
                                     "J LTI axes advanced exactly with ZOH transition matrices.");
  lin.def(py::init([linear_keys](const py::args& args, const py::kwargs& kw) {
            const LinearPlantParams lp = linear_params(gather("LinearPlant", args, kw, linear_keys));
            auto p = std::make_unique<LinearPlant>();
            Error err;
            throw_if(p->configure(lp, err), err);
            return p;
          }),
          "LinearPlant({...} or A=, B=, D=, axes=1, x0=None, T=0.01, t0=0.0, sense='outputs'|'state')");
  common_plant_methods<LinearPlant>(lin);
  lin.def_property_readonly("transitions", &transitions, "(Ad (J, n, n), Bd (J, n, m)), ZOH over T")
      .def_property_readonly("state", &linear_state, "x, shape (J, n)");

  const std::set<std::string> hyd_keys = plant_keys(PlantModel::kHydraulic, {"kind", "model_mismatch"});
  py::class_<HydraulicPlant, Plant> hyd(m, "HydraulicPlant",
                                        "Hydraulic joints (7)-(9) behind servovalves (saturation, asymmetry).");
  hyd.def(py::init([hyd_keys](const py::args& args, const py::kwargs& kw) {
            const HydraulicParams hp = hydraulic_params(gather("HydraulicPlant", args, kw, hyd_keys));
            auto p = std::make_unique<HydraulicPlant>();
            Error err;
            throw_if(p->configure(hp, err), err);
            return p;
          }),
          "HydraulicPlant({...} or axes=1, omega_h=, zeta=, K=, v_max=inf, asymmetry=0, x0=None, "
          "T=0.01, t0=0.0, sense='outputs'|'state'); per-joint values: a number or one per joint");
  common_plant_methods<HydraulicPlant>(hyd);
  hyd.def_property_readonly("transitions", [](const HydraulicPlant& p) { return transitions(p.linear()); })
      .def_property_readonly("state", [](const HydraulicPlant& p) { return linear_state(p.linear()); })
      .def(
          "valve",
          [](const HydraulicPlant& p, int joint, double v) {
            if (joint < 0 || joint >= p.inputs()) throw py::index_error("valve: joint out of range");
            return p.valve(joint, v);
          },
          py::arg("joint"), py::arg("v"), "Effective signal after saturation and asymmetry (K applied by B).");

  const std::set<std::string> arm_keys =
      plant_keys(PlantModel::kTwoLinkArm, {"kind", "axes", "model_mismatch"});
  py::class_<ArmPlant, Plant> arm(m, "ArmPlant", "2-link planar arm (1), RK4 at a sub-rate >= 1 kHz.");
  arm.def(py::init([arm_keys](const py::args& args, const py::kwargs& kw) {
            const ArmPlantParams ap = arm_params(gather("ArmPlant", args, kw, arm_keys));
            auto p = std::make_unique<ArmPlant>();
            Error err;
            throw_if(p->configure(ap, err), err);
            return p;
          }),
          "ArmPlant({...} or l1, l2, m1, m2, lc1, lc2, I1, I2, g, viscous, coulomb, coulomb_velocity, "
          "payload, tau_max, q0, qd0, T=0.01, t0=0.0, sub_rate=1000)");
  common_plant_methods<ArmPlant>(arm);
  arm.def_property_readonly("q", [](const ArmPlant& p) { return vector_out(p.q().data(), 2); })
      .def_property_readonly("qd", [](const ArmPlant& p) { return vector_out(p.qd().data(), 2); })
      .def_property_readonly("energy", &ArmPlant::energy)
      .def_property_readonly("substeps", &ArmPlant::substeps);

  // The arm model functions (1), for tests and for the computed-torque side.
  auto model = [](const py::kwargs& kw) {
    const py::dict d = gather("arm model", py::args(), kw, kArmModelKeys);
    const ArmParams a = arm_model_params(d, "arm model");
    Error err;
    throw_if(arm_validate(a, "arm", err), err);
    return a;
  };
  m.def(
      "arm_inertia",
      [model](const Array& q, const py::kwargs& kw) {
        const Mat2 M = arm_inertia(model(kw), vec2(q, "q"));
        Array out({2, 2});
        for (int r = 0; r < 2; ++r)
          for (int c = 0; c < 2; ++c) out.mutable_at(r, c) = M(r, c);
        return out;
      },
      py::arg("q"), "M(q) of (1); arm parameters as keywords.");
  m.def(
      "arm_bias",
      [model](const Array& q, const Array& qd, const py::kwargs& kw) {
        return vector_out(arm_bias(model(kw), vec2(q, "q"), vec2(qd, "qd")).data(), 2);
      },
      py::arg("q"), py::arg("qd"), "n(q, q') of (1).");
  m.def(
      "arm_tip", [model](const Array& q, const py::kwargs& kw) {
        return vector_out(arm_tip(model(kw), vec2(q, "q")).data(), 2);
      },
      py::arg("q"), "Tip position p(q).");
  m.def(
      "arm_jacobian",
      [model](const Array& q, const py::kwargs& kw) {
        const Mat2 J = arm_jacobian(model(kw), vec2(q, "q"));
        Array out({2, 2});
        for (int r = 0; r < 2; ++r)
          for (int c = 0; c < 2; ++c) out.mutable_at(r, c) = J(r, c);
        return out;
      },
      py::arg("q"), "J(q) = dp/dq.");
  m.def(
      "arm_energy",
      [model](const Array& q, const Array& qd, const py::kwargs& kw) {
        return arm_energy(model(kw), vec2(q, "q"), vec2(qd, "qd"));
      },
      py::arg("q"), py::arg("qd"), "Kinetic plus potential energy.");

  const std::set<std::string> io_keys = card_keys();
  py::class_<EmulatedIo, IoCard>(m, "EmulatedIo", "Emulated I/O card wrapping a plant.")
      .def(py::init([io_keys](Plant& plant, const py::args& args, const py::kwargs& kw) {
             const IoParams p = io_params(gather("EmulatedIo", args, kw, io_keys), plant.sensors(),
                                          plant.inputs());
             auto card = std::make_unique<EmulatedIo>();
             Error err;
             throw_if(card->configure(plant, p, err), err);
             return card;
           }),
           py::arg("plant"), py::keep_alive<1, 2>(),
           "EmulatedIo(plant, {...} or adc_quantum=0, noise_std=0, adc_min=-inf, adc_max=inf, dac_min=-inf, "
           "dac_max=inf, dac_bits=0, seed=1, fault=[{tick, ticks, channel (-1 or 'all': every one), "
           "kind, value}]) -- the [card] keys of docs/runtime-config.md")
      .def_property_readonly("input_channels", &EmulatedIo::input_channels)
      .def_property_readonly("output_channels", &EmulatedIo::output_channels)
      .def("sample", &EmulatedIo::sample, py::arg("tick"))
      .def("read",
           [](EmulatedIo& c) {
             Array y(c.input_channels());
             const bool fresh = c.read(y.mutable_data());
             return py::make_tuple(fresh, y);
           },
           "(fresh, y): the last sample; fresh is False on a dropout (stale values).")
      .def("write",
           [](EmulatedIo& c, const Array& u) { c.write(read_input(u, c.output_channels(), "write(u)").data()); },
           py::arg("u"))
      .def("dac", [](const EmulatedIo& c) { return vector_out(c.dac(), c.output_channels()); },
           "What the plant gets (after D/A clamp and quantisation).")
      .def("advance", &EmulatedIo::advance, "Step the plant one period with dac().")
      .def("reset", &EmulatedIo::reset)
      .def(
          "run",
          [](EmulatedIo& c, const Array& u_in) {
            const Array u = read_sequence(u_in, c.output_channels(), "run(u_sequence)");
            const py::ssize_t N = u.shape(0);
            const int nin = c.input_channels(), nout = c.output_channels(), no = c.plant().outputs();
            Array t(N), y({N, static_cast<py::ssize_t>(nin)}), dac({N, static_cast<py::ssize_t>(nout)}),
                yt({N, static_cast<py::ssize_t>(no)});
            py::array_t<bool> fresh(N);
            double *tp = t.mutable_data(), *yp = y.mutable_data(), *dp = dac.mutable_data(),
                   *ytp = yt.mutable_data();
            bool* fp = fresh.mutable_data();
            const double* up = u.data();
            {
              py::gil_scoped_release release;
              for (py::ssize_t k = 0; k < N; ++k) {
                tp[k] = c.plant().time();
                c.plant().true_outputs(ytp + k * no);
                c.sample(k);
                fp[k] = c.read(yp + k * nin);
                c.write(up + k * nout);
                std::copy(c.dac(), c.dac() + nout, dp + k * nout);
                c.advance();
              }
            }
            py::dict out;
            out["t"] = t;
            out["y"] = y;
            out["fresh"] = fresh;
            out["dac"] = dac;
            out["ytrue"] = yt;
            return out;
          },
          py::arg("u_sequence"),
          "Open loop through the card, ticks k = 0..N-1: sample(k), read, write(u_k), advance. Returns "
          "{'t', 'y', 'fresh', 'dac', 'ytrue'} (ytrue and t at the sample instant).");

  py::class_<Rng>(m, "Rng", "xoshiro256** seeded by splitmix64; normals by the ziggurat method.")
      .def(py::init<std::uint64_t>(), py::arg("seed") = 1)
      .def("next_u64", &Rng::next_u64)
      .def("uniform", &Rng::uniform)
      .def("normal", &Rng::normal)
      .def(
          "normals",
          [](Rng& r, py::ssize_t n) {
            if (n < 0 || n > INT32_MAX) throw py::value_error("Rng.normals: n must be in [0, 2^31)");
            Array out(n);
            r.normals(out.mutable_data(), static_cast<int>(n));
            return out;
          },
          py::arg("n"));
}

}  // namespace lqtrack::bindings

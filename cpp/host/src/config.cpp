// PLANT.toml reader: every key of docs/runtime-config.md, each checked for type and range with
// the line it is on.
#include "lqtrack/config.hpp"

#include <cmath>
#include <cstdio>
#include <cstring>
#include <initializer_list>
#include <limits>
#include <string>

#include "lqtrack/toml.hpp"

namespace lqtrack {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

using toml::Type;
using toml::Value;

// Range of a number key; the text names it in messages ("a number > 0").
struct Range {
  double lo = -kInf, hi = kInf;
  bool lo_open = false, hi_open = false;
  bool allow_inf = false;  // +-inf accepted (limits)
  const char* text = "a finite number";
};

bool in_range(const Range& r, double x) {
  if (std::isnan(x)) return false;
  if (std::isinf(x)) return r.allow_inf && ((x > 0 && r.hi == kInf) || (x < 0 && r.lo == -kInf));
  if (r.lo_open ? !(x > r.lo) : !(x >= r.lo)) return false;
  if (r.hi_open ? !(x < r.hi) : !(x <= r.hi)) return false;
  return true;
}

// A number as the user wrote it (the token from the file; element `index` of an array), or a
// default the file did not set (v null) in its shortest round-trip form. buf: 32 bytes.
const char* written(const Value* v, int index, double x, char* buf) {
  if (v != nullptr && v->type == Type::kArray) {
    v = index >= 0 && static_cast<std::size_t>(index) < v->items.size()
            ? &v->items[static_cast<std::size_t>(index)]
            : nullptr;
  }
  if (v != nullptr && !v->text.empty()) return v->text.c_str();
  return format_shortest(buf, x);
}

const Range kPositive{0.0, kInf, true, false, false, "a finite number > 0"};
const Range kPositiveOrInf{0.0, kInf, true, false, true, "a number > 0 or inf"};
const Range kNonNegative{0.0, kInf, false, false, false, "a finite number >= 0"};
const Range kAny{-kInf, kInf, false, false, false, "a finite number"};
const Range kAnyOrInf{-kInf, kInf, false, false, true, "a number (or -inf, inf)"};

class Reader {
 public:
  Reader(const char* file, Error& err) : file_(file), err_(err) {}

  Status unknown_keys(const Value& t, const char* table, std::initializer_list<const char*> ok) {
    for (std::size_t i = 0; i < t.keys.size(); ++i) {
      bool known = false;
      for (const char* k : ok) known = known || t.keys[i] == k;
      if (!known) {
        std::string list;
        for (const char* k : ok) list += (list.empty() ? "" : ", ") + std::string(k);
        return err_.set(Status::kConfigUnknownKey, "%s:%d: unknown key %s%s%s (expected one of: %s)",
                        file_, t.items[i].line, table, *table ? "." : "", t.keys[i].c_str(),
                        list.c_str());
      }
    }
    return Status::kOk;
  }

  // A sub-table, or nullptr (absent). Error when present but not a table.
  const Value* table(const Value& parent, const char* key, bool& bad) {
    bad = false;
    const Value* v = parent.find(key);
    if (v == nullptr) return nullptr;
    if (v->type != Type::kTable) {
      bad = true;
      err_.set(Status::kConfigType, "%s:%d: %s is %s, expected a [%s] table", file_, v->line, key,
               article(v->type), key);
      return nullptr;
    }
    return v;
  }

  Status missing(const char* table, const char* key, const char* expected) {
    return err_.set(Status::kConfigMissingKey, "%s: missing key %s.%s (expected %s)", file_, table,
                    key, expected);
  }

  Status number(const Value& t, const char* table, const char* key, double& out, const Range& r,
                bool required = false) {
    const Value* v = t.find(key);
    if (v == nullptr) return required ? missing(table, key, r.text) : Status::kOk;
    return number_value(*v, table, key, -1, out, r);
  }

  Status number_value(const Value& v, const char* table, const char* key, int index, double& out,
                      const Range& r) {
    char name[96];
    element_name(name, sizeof name, table, key, index);
    if (!v.is_number()) {
      return err_.set(Status::kConfigType, "%s:%d: %s is %s, expected %s", file_, v.line, name,
                      article(v.type), r.text);
    }
    const double x = v.as_number();
    if (!in_range(r, x)) {
      char buf[32];
      return err_.set(Status::kConfigRange, "%s:%d: %s = %s, expected %s", file_, v.line, name,
                      written(&v, -1, x, buf), r.text);
    }
    out = x;
    return Status::kOk;
  }

  // key <= bound_key, both read already (x, bound: their values, defaults when absent).
  Status not_above(const Value& t, const char* table, const char* key, double x,
                   const char* bound_key, double bound) {
    if (x <= bound) return Status::kOk;
    const Value* v = t.find(key);
    const Value* b = t.find(bound_key);
    const Value* at = v ? v : b;
    char xt[32], bt[32];
    return err_.set(Status::kConfigRange, "%s:%d: %s.%s = %s, expected <= %s.%s = %s", file_,
                    at ? at->line : t.line, table, key, written(v, -1, x, xt), table, bound_key,
                    written(b, -1, bound, bt));
  }

  Status integer(const Value& t, const char* table, const char* key, std::int64_t& out,
                 std::int64_t lo, std::int64_t hi, const char* text, bool required = false) {
    const Value* v = t.find(key);
    if (v == nullptr) return required ? missing(table, key, text) : Status::kOk;
    return integer_value(*v, table, key, -1, out, lo, hi, text);
  }

  Status integer_value(const Value& v, const char* table, const char* key, int index,
                       std::int64_t& out, std::int64_t lo, std::int64_t hi, const char* text) {
    char name[96];
    element_name(name, sizeof name, table, key, index);
    if (v.type != Type::kInteger) {
      return err_.set(Status::kConfigType, "%s:%d: %s is %s, expected %s", file_, v.line, name,
                      article(v.type), text);
    }
    if (v.integer < lo || v.integer > hi) {
      char buf[32];
      return err_.set(Status::kConfigRange, "%s:%d: %s = %s, expected %s", file_, v.line, name,
                      written(&v, -1, static_cast<double>(v.integer), buf), text);
    }
    out = v.integer;
    return Status::kOk;
  }

  Status boolean(const Value& t, const char* table, const char* key, bool& out) {
    const Value* v = t.find(key);
    if (v == nullptr) return Status::kOk;
    if (v->type != Type::kBool) {
      return err_.set(Status::kConfigType, "%s:%d: %s.%s is %s, expected true or false", file_,
                      v->line, table, key, article(v->type));
    }
    out = v->boolean;
    return Status::kOk;
  }

  // A string out of `choices`; index into it.
  Status choice(const Value& t, const char* table, const char* key,
                std::initializer_list<const char*> choices, int& out, bool required = false) {
    std::string list;
    for (const char* c : choices) list += (list.empty() ? "\"" : ", \"") + std::string(c) + "\"";
    const Value* v = t.find(key);
    if (v == nullptr) return required ? missing(table, key, ("one of " + list).c_str()) : Status::kOk;
    if (v->type != Type::kString) {
      return err_.set(Status::kConfigType, "%s:%d: %s.%s is %s, expected one of %s", file_,
                      v->line, table, key, article(v->type), list.c_str());
    }
    int i = 0;
    for (const char* c : choices) {
      if (v->str == c) {
        out = i;
        return Status::kOk;
      }
      ++i;
    }
    return err_.set(Status::kConfigRange, "%s:%d: %s.%s = \"%.40s\", expected one of %s", file_,
                    v->line, table, key, v->str.c_str(), list.c_str());
  }

  // One number for every element, or an array of exactly `count` (what `per` names: "axis",
  // "input channel", ...).
  Status per(const Value& t, const char* table, const char* key, int count, const char* what,
             double* out, const Range& r) {
    const Value* v = t.find(key);
    if (v == nullptr) return Status::kOk;
    if (v->type != Type::kArray) {
      double x = 0.0;
      if (v->is_number()) {
        if (number_value(*v, table, key, -1, x, r) != Status::kOk) return err_.status;
        for (int i = 0; i < count; ++i) out[i] = x;
        return Status::kOk;
      }
      return err_.set(Status::kConfigType, "%s:%d: %s.%s is %s, expected %s or an array of %d (one per %s)",
                      file_, v->line, table, key, article(v->type), r.text, count, what);
    }
    if (static_cast<int>(v->items.size()) != count) {
      return err_.set(Status::kConfigRange,
                      "%s:%d: %s.%s has %zu values, expected one value or an array of %d (one per %s)",
                      file_, v->line, table, key, v->items.size(), count, what);
    }
    for (int i = 0; i < count; ++i) {
      if (number_value(v->items[static_cast<std::size_t>(i)], table, key, i, out[i], r) != Status::kOk) {
        return err_.status;
      }
    }
    return Status::kOk;
  }

  Status per_int(const Value& t, const char* table, const char* key, int count, const char* what,
                 int* out, std::int64_t lo, std::int64_t hi, const char* text) {
    const Value* v = t.find(key);
    if (v == nullptr) return Status::kOk;
    std::int64_t x = 0;
    if (v->type != Type::kArray) {
      if (integer_value(*v, table, key, -1, x, lo, hi, text) != Status::kOk) return err_.status;
      for (int i = 0; i < count; ++i) out[i] = static_cast<int>(x);
      return Status::kOk;
    }
    if (static_cast<int>(v->items.size()) != count) {
      return err_.set(Status::kConfigRange,
                      "%s:%d: %s.%s has %zu values, expected one value or an array of %d (one per %s)",
                      file_, v->line, table, key, v->items.size(), count, what);
    }
    for (int i = 0; i < count; ++i) {
      if (integer_value(v->items[static_cast<std::size_t>(i)], table, key, i, x, lo, hi, text) !=
          Status::kOk) {
        return err_.status;
      }
      out[i] = static_cast<int>(x);
    }
    return Status::kOk;
  }

  // An array of exactly `count` numbers.
  Status fixed_array(const Value& v, const char* table, const char* key, int count, double* out,
                     const Range& r) {
    if (v.type != Type::kArray || static_cast<int>(v.items.size()) != count) {
      if (v.type != Type::kArray) {
        return err_.set(Status::kConfigType, "%s:%d: %s.%s is %s, expected an array of %d numbers",
                        file_, v.line, table, key, article(v.type), count);
      }
      return err_.set(Status::kConfigRange, "%s:%d: %s.%s has %zu values, expected %d", file_,
                      v.line, table, key, v.items.size(), count);
    }
    for (int i = 0; i < count; ++i) {
      if (number_value(v.items[static_cast<std::size_t>(i)], table, key, i, out[i], r) != Status::kOk) {
        return err_.status;
      }
    }
    return Status::kOk;
  }

  // A matrix as an array of `rows` arrays of equal length (cols out, 1..max_cols).
  Status matrix(const Value& t, const char* table, const char* key, int max_rows, int max_cols,
                int& rows, int& cols, double* out, int stride) {
    const Value* v = t.find(key);
    if (v == nullptr) return missing(table, key, "an array of arrays of numbers (a matrix)");
    if (v->type != Type::kArray || v->items.empty() || v->items.size() > static_cast<std::size_t>(max_rows)) {
      return err_.set(v->type != Type::kArray ? Status::kConfigType : Status::kConfigRange,
                      "%s:%d: %s.%s must be an array of 1..%d rows (arrays of numbers)", file_,
                      v->line, table, key, max_rows);
    }
    rows = static_cast<int>(v->items.size());
    cols = -1;
    for (int i = 0; i < rows; ++i) {
      const Value& row = v->items[static_cast<std::size_t>(i)];
      if (row.type != Type::kArray) {
        return err_.set(Status::kConfigType, "%s:%d: %s.%s row %d is %s, expected an array of numbers",
                        file_, row.line, table, key, i, article(row.type));
      }
      const int c = static_cast<int>(row.items.size());
      if (cols < 0) cols = c;
      if (c != cols || c < 1 || c > max_cols) {
        return err_.set(Status::kConfigRange,
                        "%s:%d: %s.%s row %d has %d columns, expected %s", file_, row.line, table,
                        key, i, c, cols == c ? "1..the size limit" : "the same as row 0");
      }
      for (int j = 0; j < c; ++j) {
        const Value& e = row.items[static_cast<std::size_t>(j)];
        char name[64];
        std::snprintf(name, sizeof name, "%s[%d]", key, i);
        if (number_value(e, table, name, j, out[i * stride + j], kAny) != Status::kOk) return err_.status;
      }
    }
    return Status::kOk;
  }

  const char* file() const { return file_; }
  Error& err() { return err_; }

 private:
  const char* file_;
  Error& err_;

  static const char* article(Type t) {
    switch (t) {
      case Type::kString: return "a string";
      case Type::kInteger: return "an integer";
      case Type::kFloat: return "a float";
      case Type::kBool: return "a boolean";
      case Type::kArray: return "an array";
      case Type::kTable: return "a table";
    }
    return "a value";
  }

  static void element_name(char* buf, std::size_t size, const char* table, const char* key, int index) {
    if (index >= 0) {
      std::snprintf(buf, size, "%s%s%s[%d]", table, *table ? "." : "", key, index);
    } else {
      std::snprintf(buf, size, "%s%s%s", table, *table ? "." : "", key);
    }
  }
};

#define LQ_TRY(expr)                          \
  do {                                        \
    if ((expr) != Status::kOk) return err.status; \
  } while (0)

const char* const kReactionNames[] = {"zero", "hold", "stop"};

Status read_reaction(Reader& rd, const Value& t, const char* key, Reaction& out) {
  int i = -1;
  if (rd.choice(t, "faults", key, {"zero", "hold", "stop"}, i) != Status::kOk) return rd.err().status;
  if (i >= 0) out = static_cast<Reaction>(i + 1);
  return Status::kOk;
}

// x0 for a linear kind: n numbers for every axis, or `axes` arrays of n.
Status read_x0(Reader& rd, const Value& plant, int axes, int n, double (*x0)[kMaxStates]) {
  Error& err = rd.err();
  const Value* v = plant.find("x0");
  if (v == nullptr) return Status::kOk;
  if (v->type == Type::kArray && !v->items.empty() && v->items[0].type == Type::kArray) {
    if (static_cast<int>(v->items.size()) != axes) {
      return err.set(Status::kConfigRange, "%s:%d: plant.x0 has %zu rows, expected %d (one per axis) or one array of %d numbers",
                     rd.file(), v->line, v->items.size(), axes, n);
    }
    for (int j = 0; j < axes; ++j) {
      char key[32];
      std::snprintf(key, sizeof key, "x0[%d]", j);
      LQ_TRY(rd.fixed_array(v->items[static_cast<std::size_t>(j)], "plant", key, n, x0[j], kAny));
    }
    return Status::kOk;
  }
  LQ_TRY(rd.fixed_array(*v, "plant", "x0", n, x0[0], kAny));
  for (int j = 1; j < axes; ++j) {
    for (int i = 0; i < n; ++i) x0[j][i] = x0[0][i];
  }
  return Status::kOk;
}

Status read_plant(Reader& rd, const Value& plant, RunConfig& cfg) {
  Error& err = rd.err();
  int kind = -1;
  LQ_TRY(rd.choice(plant, "plant", "kind",
                   {"hydraulic", "single_integrator", "double_integrator", "lti", "two_link_arm"}, kind,
                   true));
  static const char* const kinds[] = {"hydraulic", "single_integrator", "double_integrator", "lti",
                                      "two_link_arm"};
  cfg.kind = kinds[kind];
  const bool arm = kind == 4;
  switch (kind) {
    case 0:
      LQ_TRY(rd.unknown_keys(plant, "plant", {"kind", "axes", "sense", "x0", "omega_h", "zeta", "K", "v_max", "asymmetry"}));
      break;
    case 1:
      LQ_TRY(rd.unknown_keys(plant, "plant", {"kind", "axes", "sense", "x0", "K"}));
      break;
    case 2:
      LQ_TRY(rd.unknown_keys(plant, "plant", {"kind", "axes", "sense", "x0"}));
      break;
    case 3:
      LQ_TRY(rd.unknown_keys(plant, "plant", {"kind", "axes", "sense", "x0", "A", "B", "D"}));
      break;
    default:
      LQ_TRY(rd.unknown_keys(plant, "plant", {"kind", "axes", "l1", "l2", "m1", "m2", "lc1", "lc2", "I1", "I2", "g", "viscous", "coulomb", "coulomb_velocity", "payload", "tau_max", "sub_rate", "q0", "qd0"}));
      break;
  }
  std::int64_t axes = arm ? 2 : 1;
  LQ_TRY(rd.integer(plant, "plant", "axes", axes, arm ? 2 : 1, arm ? 2 : kMaxAxes,
                    arm ? "2 (the two-link arm has two task axes)" : "an integer 1..8"));
  cfg.axes = static_cast<int>(axes);
  const int J = cfg.axes;
  HardwareParams& hw = cfg.hardware;
  ControllerOptions& c = cfg.controller;

  if (arm) {
    hw.kind = PlantKind::kArm;
    ArmPlantParams& a = hw.arm;
    ArmParams& m = a.arm;
    LQ_TRY(rd.number(plant, "plant", "l1", m.l1, kPositive));
    LQ_TRY(rd.number(plant, "plant", "l2", m.l2, kPositive));
    LQ_TRY(rd.number(plant, "plant", "m1", m.m1, kPositive));
    LQ_TRY(rd.number(plant, "plant", "m2", m.m2, kPositive));
    LQ_TRY(rd.number(plant, "plant", "lc1", m.lc1, kNonNegative));
    LQ_TRY(rd.number(plant, "plant", "lc2", m.lc2, kNonNegative));
    LQ_TRY(rd.number(plant, "plant", "I1", m.I1, kNonNegative));
    LQ_TRY(rd.number(plant, "plant", "I2", m.I2, kNonNegative));
    LQ_TRY(rd.number(plant, "plant", "g", m.g, kNonNegative));
    LQ_TRY(rd.number(plant, "plant", "payload", m.payload, kNonNegative));
    LQ_TRY(rd.number(plant, "plant", "coulomb_velocity", m.coulomb_velocity, kPositive));
    LQ_TRY(rd.not_above(plant, "plant", "lc1", m.lc1, "l1", m.l1));
    LQ_TRY(rd.not_above(plant, "plant", "lc2", m.lc2, "l2", m.l2));
    if (const Value* v = plant.find("viscous")) LQ_TRY(rd.fixed_array(*v, "plant", "viscous", 2, m.viscous, kNonNegative));
    if (const Value* v = plant.find("coulomb")) LQ_TRY(rd.fixed_array(*v, "plant", "coulomb", 2, m.coulomb, kNonNegative));
    LQ_TRY(rd.per(plant, "plant", "tau_max", 2, "joint", a.tau_max, kPositiveOrInf));
    const Range sub{1000.0, 1e7, false, false, false, "a number in [1000, 1e7] Hz"};
    LQ_TRY(rd.number(plant, "plant", "sub_rate", a.sub_rate, sub));
    if (const Value* v = plant.find("q0")) LQ_TRY(rd.fixed_array(*v, "plant", "q0", 2, a.q0, kAny));
    if (const Value* v = plant.find("qd0")) LQ_TRY(rd.fixed_array(*v, "plant", "qd0", 2, a.qd0, kAny));
    cfg.states = 4;
    cfg.inputs = 1;
    cfg.outputs = 1;
    c.source = FeedbackSource::kArmKinematics;
    c.input_channels = 4;
    c.output_channels = 2;
    c.map_rows = 1;
    c.map_cols = 2;
    c.output_map[0][0] = 1.0;
    return Status::kOk;
  }

  int sense = 0;
  LQ_TRY(rd.choice(plant, "plant", "sense", {"outputs", "state"}, sense));
  const SenseMode mode = sense == 1 ? SenseMode::kState : SenseMode::kOutputs;
  LtiAxisParams axis;
  if (kind == 0) {
    hw.kind = PlantKind::kHydraulic;
    HydraulicParams& h = hw.hydraulic;
    h.joints = J;
    h.sense = mode;
    double omega[kMaxAxes], zeta[kMaxAxes], K[kMaxAxes], vmax[kMaxAxes], asym[kMaxAxes];
    for (int j = 0; j < kMaxAxes; ++j) {
      const HydraulicJointParams d;
      omega[j] = d.omega_h, zeta[j] = d.zeta, K[j] = d.K, vmax[j] = d.v_max, asym[j] = d.asymmetry;
    }
    LQ_TRY(rd.per(plant, "plant", "omega_h", J, "axis", omega, kPositive));
    LQ_TRY(rd.per(plant, "plant", "zeta", J, "axis", zeta, kPositive));
    LQ_TRY(rd.per(plant, "plant", "K", J, "axis", K, kPositive));
    LQ_TRY(rd.per(plant, "plant", "v_max", J, "axis", vmax, kPositiveOrInf));
    const Range a{-1.0, 1.0, true, true, false, "a number in (-1, 1)"};
    LQ_TRY(rd.per(plant, "plant", "asymmetry", J, "axis", asym, a));
    double x0[kMaxAxes][kMaxStates] = {};
    LQ_TRY(read_x0(rd, plant, J, 3, x0));
    for (int j = 0; j < J; ++j) {
      HydraulicJointParams& jp = h.joint[j];
      jp.omega_h = omega[j], jp.zeta = zeta[j], jp.K = K[j], jp.v_max = vmax[j], jp.asymmetry = asym[j];
      for (int i = 0; i < 3; ++i) jp.z0[i] = x0[j][i];
    }
    axis = hydraulic_axis(omega[0], zeta[0], K[0]);
  } else {
    hw.kind = PlantKind::kLinear;
    LinearPlantParams& L = hw.linear;
    if (kind == 1) {
      double K[kMaxAxes];
      for (double& k : K) k = 1.0;
      LQ_TRY(rd.per(plant, "plant", "K", J, "axis", K, kPositive));
      for (int j = 0; j < J; ++j) L.axis[j] = single_integrator_axis(K[j]);
    } else if (kind == 2) {
      for (int j = 0; j < J; ++j) L.axis[j] = double_integrator_axis();
    } else {
      LtiAxisParams ax;
      int n = 0, n2 = 0, m = 0, p = 0, nd = 0;
      LQ_TRY(rd.matrix(plant, "plant", "A", kMaxStates, kMaxStates, n, n2, &ax.A[0][0], kMaxStates));
      if (n2 != n) {
        return err.set(Status::kConfigRange, "%s:%d: plant.A is %dx%d, expected a square matrix",
                       rd.file(), plant.find("A")->line, n, n2);
      }
      int nb = 0;
      LQ_TRY(rd.matrix(plant, "plant", "B", kMaxStates, kMaxInputs, nb, m, &ax.B[0][0], kMaxInputs));
      if (nb != n) {
        return err.set(Status::kConfigRange, "%s:%d: plant.B has %d rows, expected %d (the states of A)",
                       rd.file(), plant.find("B")->line, nb, n);
      }
      LQ_TRY(rd.matrix(plant, "plant", "D", kMaxOutputs, kMaxStates, p, nd, &ax.D[0][0], kMaxStates));
      if (nd != n) {
        return err.set(Status::kConfigRange, "%s:%d: plant.D has %d columns, expected %d (the states of A)",
                       rd.file(), plant.find("D")->line, nd, n);
      }
      ax.n = n, ax.m = m, ax.p = p;
      for (int j = 0; j < J; ++j) L.axis[j] = ax;
    }
    L.axes = J;
    L.sense = mode;
    double x0[kMaxAxes][kMaxStates] = {};
    LQ_TRY(read_x0(rd, plant, J, L.axis[0].n, x0));
    for (int j = 0; j < J; ++j) {
      for (int i = 0; i < L.axis[0].n; ++i) L.axis[j].x0[i] = x0[j][i];
    }
    axis = L.axis[0];
  }
  cfg.states = axis.n;
  cfg.inputs = axis.m;
  cfg.outputs = axis.p;
  const int per_axis = mode == SenseMode::kState ? axis.n : axis.p;
  if (J * per_axis > kMaxChannels || J * axis.m > kMaxChannels) {
    const Value* s = plant.find("sense");
    return err.set(Status::kConfigRange,
                   "%s:%d: plant.axes = %d with sense = \"%s\" needs %d input and %d output channels, expected at most %d (the card's channels)",
                   rd.file(), s ? s->line : plant.line, J, sense ? "state" : "outputs", J * per_axis,
                   J * axis.m, kMaxChannels);
  }
  c.source = FeedbackSource::kChannels;
  c.input_channels = J * per_axis;
  c.output_channels = J * axis.m;
  c.map_rows = axis.p;
  c.map_cols = per_axis;
  for (int i = 0; i < axis.p; ++i) {
    for (int k = 0; k < per_axis; ++k) {
      c.output_map[i][k] = mode == SenseMode::kState ? axis.D[i][k] : (i == k ? 1.0 : 0.0);
    }
  }
  return Status::kOk;
}

Status read_card(Reader& rd, const Value& card, RunConfig& cfg) {
  Error& err = rd.err();
  LQ_TRY(rd.unknown_keys(card, "card", {"adc_quantum", "noise_std", "adc_min", "adc_max", "dac_min",
                                        "dac_max", "dac_bits", "seed", "fault", "stall"}));
  IoParams& io = cfg.hardware.io;
  const int nin = cfg.controller.input_channels, nout = cfg.controller.output_channels;
  double q[kMaxChannels] = {}, noise[kMaxChannels] = {}, lo[kMaxChannels], hi[kMaxChannels];
  double dlo[kMaxChannels], dhi[kMaxChannels];
  int bits[kMaxChannels] = {};
  for (int i = 0; i < kMaxChannels; ++i) lo[i] = dlo[i] = -kInf, hi[i] = dhi[i] = kInf;
  LQ_TRY(rd.per(card, "card", "adc_quantum", nin, "input channel", q, kNonNegative));
  LQ_TRY(rd.per(card, "card", "noise_std", nin, "input channel", noise, kNonNegative));
  LQ_TRY(rd.per(card, "card", "adc_min", nin, "input channel", lo, kAnyOrInf));
  LQ_TRY(rd.per(card, "card", "adc_max", nin, "input channel", hi, kAnyOrInf));
  LQ_TRY(rd.per(card, "card", "dac_min", nout, "output channel", dlo, kAnyOrInf));
  LQ_TRY(rd.per(card, "card", "dac_max", nout, "output channel", dhi, kAnyOrInf));
  LQ_TRY(rd.per_int(card, "card", "dac_bits", nout, "output channel", bits, 0, 24, "an integer 0..24"));
  char lo_text[32], hi_text[32];
  for (int i = 0; i < nin; ++i) {
    if (!(lo[i] < hi[i])) {
      const Value* vlo = card.find("adc_min");
      const Value* vhi = card.find("adc_max");
      const Value* v = vlo ? vlo : vhi;
      return err.set(Status::kConfigRange, "%s:%d: card.adc_min[%d] = %s is not below card.adc_max[%d] = %s",
                     rd.file(), v ? v->line : card.line, i, written(vlo, i, lo[i], lo_text), i,
                     written(vhi, i, hi[i], hi_text));
    }
    io.in[i].quantum = q[i], io.in[i].noise_std = noise[i], io.in[i].min = lo[i], io.in[i].max = hi[i];
  }
  for (int i = 0; i < nout; ++i) {
    if (!(dlo[i] < dhi[i]) || !(dlo[i] <= 0.0 && dhi[i] >= 0.0)) {
      const Value* vlo = card.find("dac_min");
      const Value* vhi = card.find("dac_max");
      const Value* v = vlo ? vlo : vhi;
      return err.set(Status::kConfigRange,
                     "%s:%d: card.dac_min[%d] = %s, card.dac_max[%d] = %s: expected dac_min < dac_max with 0 between them",
                     rd.file(), v ? v->line : card.line, i, written(vlo, i, dlo[i], lo_text), i,
                     written(vhi, i, dhi[i], hi_text));
    }
    if (bits[i] > 0 && (std::isinf(dlo[i]) || std::isinf(dhi[i]))) {
      const Value* v = card.find("dac_bits");
      char index[16] = "";
      if (v != nullptr && v->type == Type::kArray) std::snprintf(index, sizeof index, "[%d]", i);
      return err.set(Status::kConfigRange,
                     "%s:%d: card.dac_bits%s = %s needs a finite card.dac_min and card.dac_max",
                     rd.file(), v ? v->line : card.line, index, written(v, i, bits[i], lo_text));
    }
    io.out[i].min = dlo[i], io.out[i].max = dhi[i], io.out[i].bits = bits[i];
  }
  std::int64_t seed = 1;
  LQ_TRY(rd.integer(card, "card", "seed", seed, 0, std::numeric_limits<std::int64_t>::max(),
                    "an integer >= 0"));
  io.seed = static_cast<std::uint64_t>(seed);

  if (const Value* f = card.find("fault")) {
    if (f->type != Type::kArray || !f->array_of_tables) {
      return err.set(Status::kConfigType, "%s:%d: card.fault must be [[card.fault]] tables", rd.file(), f->line);
    }
    if (f->items.size() > static_cast<std::size_t>(kMaxFaultEvents)) {
      return err.set(Status::kConfigRange, "%s:%d: %zu [[card.fault]] events, expected at most %d",
                     rd.file(), f->items.back().line, f->items.size(), kMaxFaultEvents);
    }
    io.faults = static_cast<int>(f->items.size());
    for (std::size_t i = 0; i < f->items.size(); ++i) {
      const Value& e = f->items[i];
      char table[48];
      std::snprintf(table, sizeof table, "card.fault[%zu]", i);
      LQ_TRY(rd.unknown_keys(e, table, {"kind", "tick", "ticks", "channel", "value"}));
      FaultEvent& ev = io.fault[i];
      int kind = -1;
      LQ_TRY(rd.choice(e, table, "kind", {"nan", "inf", "-inf", "value", "offset", "stale"}, kind, true));
      const char* names[] = {"nan", "inf", "-inf", "value", "offset", "stale"};
      if (!parse_fault_kind(names[kind], ev.kind)) {
        return err.set(Status::kConfigRange, "%s:%d: %s.kind = \"%s\" not known to the card",
                       rd.file(), e.line, table, names[kind]);
      }
      std::int64_t x = 0;
      LQ_TRY(rd.integer(e, table, "tick", x, 0, std::int64_t{1} << 50, "an integer >= 0", true));
      ev.first_tick = x;
      x = 1;
      LQ_TRY(rd.integer(e, table, "ticks", x, 1, std::int64_t{1} << 50, "an integer >= 1"));
      ev.ticks = x;
      x = kAllChannels;
      char text[64];
      std::snprintf(text, sizeof text, "an input channel 0..%d, or -1 for all", nin - 1);
      LQ_TRY(rd.integer(e, table, "channel", x, -1, nin - 1, text));
      ev.channel = static_cast<int>(x);
      ev.value = 0.0;
      LQ_TRY(rd.number(e, table, "value", ev.value, kAny));
    }
  }
  if (const Value* s = card.find("stall")) {
    if (s->type != Type::kArray || !s->array_of_tables) {
      return err.set(Status::kConfigType, "%s:%d: card.stall must be [[card.stall]] tables", rd.file(), s->line);
    }
    if (s->items.size() > static_cast<std::size_t>(kMaxFaultEvents)) {
      return err.set(Status::kConfigRange, "%s:%d: %zu [[card.stall]] events, expected at most %d",
                     rd.file(), s->items.back().line, s->items.size(), kMaxFaultEvents);
    }
    cfg.stalls = static_cast<int>(s->items.size());
    for (std::size_t i = 0; i < s->items.size(); ++i) {
      const Value& e = s->items[i];
      char table[48];
      std::snprintf(table, sizeof table, "card.stall[%zu]", i);
      LQ_TRY(rd.unknown_keys(e, table, {"tick", "seconds"}));
      std::int64_t x = 0;
      LQ_TRY(rd.integer(e, table, "tick", x, 0, std::int64_t{1} << 50, "an integer >= 0", true));
      cfg.stall[i].tick = x;
      const Range sec{0.0, 10.0, true, false, false, "a number in (0, 10] s"};
      LQ_TRY(rd.number(e, table, "seconds", cfg.stall[i].seconds, sec, true));
    }
  }
  return Status::kOk;
}

Status read_controller(Reader& rd, const Value& t, const Value& plant, RunConfig& cfg) {
  Error& err = rd.err();
  ControllerOptions& c = cfg.controller;
  LQ_TRY(rd.unknown_keys(t, "controller", {"rate_hz", "delay", "at_end", "u_max", "stop_decel"}));
  const Range rate{0.0, 1e6, true, false, false, "a number > 0 and <= 1e6, the controller rate in Hz"};
  LQ_TRY(rd.number(t, "controller", "rate_hz", c.rate_hz, rate, true));
  LQ_TRY(rd.boolean(t, "controller", "delay", c.delay));
  int at_end = 0;
  LQ_TRY(rd.choice(t, "controller", "at_end", {"hold", "stop", "repeat"}, at_end));
  c.at_end = static_cast<AtEnd>(at_end);
  LQ_TRY(rd.per(t, "controller", "u_max", c.output_channels, "output channel", c.u_max, kPositiveOrInf));
  LQ_TRY(rd.per(t, "controller", "stop_decel", cfg.axes, "axis", c.stop_decel, kPositive));
  if (cfg.hardware.kind == PlantKind::kArm) {
    const double ratio = cfg.hardware.arm.sub_rate / c.rate_hz;
    if (std::fabs(ratio - std::round(ratio)) > 1e-9 * ratio || std::round(ratio) < 1.0) {
      const Value* rate_v = t.find("rate_hz");
      const Value* sub_v = plant.find("sub_rate");
      char rate_text[32], sub_text[32];
      return err.set(Status::kConfigRange,
                     "%s:%d: plant.sub_rate = %s Hz is not an integer multiple of controller.rate_hz = %s Hz",
                     rd.file(), sub_v ? sub_v->line : rate_v->line,
                     written(sub_v, -1, cfg.hardware.arm.sub_rate, sub_text),
                     written(rate_v, -1, c.rate_hz, rate_text));
    }
  }
  return Status::kOk;
}

Status read_faults(Reader& rd, const Value& t, RunConfig& cfg) {
  Error& err = rd.err();
  ControllerOptions& c = cfg.controller;
  LQ_TRY(rd.unknown_keys(t, "faults", {"reaction", "sensor_reaction", "dropout_reaction", "watchdog_reaction",
                                       "saturation_reaction", "overrun_reaction", "post_fault_time",
                                       "sensor_limit", "dropout_limit", "watchdog_limit", "saturation_time",
                                       "overrun_limit"}));
  Reaction all = Reaction::kStop;
  LQ_TRY(read_reaction(rd, t, "reaction", all));
  c.sensor_reaction = c.dropout_reaction = c.watchdog_reaction = c.saturation_reaction =
      c.overrun_reaction = all;
  LQ_TRY(read_reaction(rd, t, "sensor_reaction", c.sensor_reaction));
  LQ_TRY(read_reaction(rd, t, "dropout_reaction", c.dropout_reaction));
  LQ_TRY(read_reaction(rd, t, "watchdog_reaction", c.watchdog_reaction));
  LQ_TRY(read_reaction(rd, t, "saturation_reaction", c.saturation_reaction));
  LQ_TRY(read_reaction(rd, t, "overrun_reaction", c.overrun_reaction));
  const Range post{0.0, 1e6, false, false, false, "a number in [0, 1e6] s"};
  LQ_TRY(rd.number(t, "faults", "post_fault_time", c.post_fault_time, post));
  LQ_TRY(rd.per(t, "faults", "sensor_limit", c.input_channels, "input channel", c.sensor_limit, kPositiveOrInf));
  std::int64_t x = 0;
  LQ_TRY(rd.integer(t, "faults", "dropout_limit", x, 0, 1 << 30, "an integer >= 0"));
  c.dropout_limit = static_cast<int>(x);
  if (t.find("watchdog_limit") != nullptr) {
    c.watchdog = true;
    LQ_TRY(rd.per(t, "faults", "watchdog_limit", cfg.axes, "axis", c.watchdog_limit, kPositive));
  }
  if (t.find("saturation_time") != nullptr) {
    c.saturation_check = true;
    const Range sat{0.0, 1e6, false, false, false, "a number in [0, 1e6] s"};
    LQ_TRY(rd.number(t, "faults", "saturation_time", c.saturation_time, sat));
  }
  x = 0;
  LQ_TRY(rd.integer(t, "faults", "overrun_limit", x, 0, 1 << 30, "an integer >= 0"));
  c.overrun_limit = static_cast<int>(x);
  return Status::kOk;
}

Status read_config(const Value& root, const char* file, RunConfig& cfg, Error& err) {
  cfg = RunConfig();
  cfg.source = file;
  Reader rd(file, err);
  LQ_TRY(rd.unknown_keys(root, "", {"plant", "card", "controller", "faults"}));
  bool bad = false;
  const Value* plant = rd.table(root, "plant", bad);
  if (bad) return err.status;
  if (plant == nullptr) return rd.missing("plant", "kind", "a [plant] table with kind = \"hydraulic\", ...");
  LQ_TRY(read_plant(rd, *plant, cfg));
  const Value* card = rd.table(root, "card", bad);
  if (bad) return err.status;
  const Value empty;
  LQ_TRY(read_card(rd, card ? *card : empty, cfg));
  const Value* controller = rd.table(root, "controller", bad);
  if (bad) return err.status;
  if (controller == nullptr) {
    return rd.missing("controller", "rate_hz", "a [controller] table with rate_hz, the controller rate in Hz");
  }
  LQ_TRY(read_controller(rd, *controller, *plant, cfg));
  const Value* faults = rd.table(root, "faults", bad);
  if (bad) return err.status;
  LQ_TRY(read_faults(rd, faults ? *faults : empty, cfg));
  return Status::kOk;
}

}  // namespace

Status load_config_text(const char* text, std::size_t size, const char* name, RunConfig& cfg,
                        Error& err) {
  toml::Value root;
  if (toml::parse(text, size, name, root, err) != Status::kOk) return err.status;
  return read_config(root, name, cfg, err);
}

Status load_config_file(const char* path, RunConfig& cfg, Error& err) {
  toml::Value root;
  if (toml::parse_file(path, root, err) != Status::kOk) return err.status;
  return read_config(root, path, cfg, err);
}

TableExpect table_expect(const RunConfig& cfg) {
  TableExpect e;
  e.axes = cfg.axes;
  e.feedback = cfg.controller.map_cols;
  e.inputs = cfg.inputs;
  e.outputs = cfg.outputs;
  e.period = 1.0 / cfg.controller.rate_hz;
  e.need_trajectory = cfg.controller.watchdog;
  return e;
}

Status check_table(const RunConfig& cfg, const Table& table, const char* table_name, Error& err) {
  const bool arm = cfg.hardware.kind == PlantKind::kArm;
  const bool ct = table.law() == Law::kComputedTorque;
  if (arm != ct) {
    return err.set(Status::kTableExpectMismatch,
                   "%s: law %s cannot drive plant.kind = \"%s\" (%s: expected %s)", table_name,
                   law_name(table.law()), cfg.kind.c_str(), cfg.source.c_str(),
                   arm ? "a computed_torque table for the two_link_arm"
                       : "a linear-plant law; computed_torque needs plant.kind = \"two_link_arm\"");
  }
  if (ct && table.model_size() != kArmModelParams) {
    return err.set(Status::kTableExpectMismatch, "%s: computed_torque table has %d model values, expected %d (l1, l2, m1, m2, lc1, lc2, I1, I2, g)",
                   table_name, table.model_size(), kArmModelParams);
  }
  if (table.feedback() != cfg.controller.map_cols || table.outputs() != cfg.controller.map_rows ||
      table.axes() != cfg.axes || table.inputs() != cfg.inputs) {
    return err.set(Status::kTableExpectMismatch,
                   "%s: %d axes with feedback %d, inputs %d, outputs %d; %s (plant.sense) expects %d axes with feedback %d, inputs %d, outputs %d",
                   table_name, table.axes(), table.feedback(), table.inputs(), table.outputs(),
                   cfg.source.c_str(), cfg.axes, cfg.controller.map_cols, cfg.inputs, cfg.outputs);
  }
  return Status::kOk;
}

}  // namespace lqtrack

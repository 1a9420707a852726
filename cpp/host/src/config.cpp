// PLANT.toml reader: every key of docs/runtime-config.md, each checked for type and range with
// the line it is on.
#include "lqtrack/config.hpp"

#include <cfloat>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <initializer_list>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "lqtrack/linear_plant.hpp"
#include "lqtrack/plant_schema.hpp"
#include "lqtrack/toml.hpp"
#include "lqtrack/urdf_model.hpp"
#include "lqtrack/urdf_plant.hpp"
#include "lqtrack/zoh.hpp"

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

const Range kAny{-kInf, kInf, false, false, false, "a finite number"};

// Levenshtein distance, for "did you mean" (keys are short: the rows fit on the stack).
std::size_t edit_distance(const std::string& a, const char* b) {
  const std::size_t nb = std::strlen(b);
  if (a.size() > 64 || nb > 64) return 1000;
  std::size_t prev[65], cur[65];
  for (std::size_t j = 0; j <= nb; ++j) prev[j] = j;
  for (std::size_t i = 1; i <= a.size(); ++i) {
    cur[0] = i;
    for (std::size_t j = 1; j <= nb; ++j) {
      const std::size_t sub = prev[j - 1] + (a[i - 1] == b[j - 1] ? 0 : 1);
      cur[j] = std::min({prev[j] + 1, cur[j - 1] + 1, sub});
    }
    std::copy(cur, cur + nb + 1, prev);
  }
  return prev[nb];
}

// "did you mean X? " for the closest valid key within a third of its length, else "".
std::string did_you_mean(const std::string& name, const std::vector<const char*>& valid) {
  const char* best = nullptr;
  std::size_t best_d = 0;
  for (const char* k : valid) {
    const std::size_t d = edit_distance(name, k);
    if (best == nullptr || d < best_d) best = k, best_d = d;
  }
  if (best == nullptr || best_d > std::max<std::size_t>(1, std::strlen(best) / 3)) return "";
  return std::string("did you mean ") + best + "? ";
}

class Reader {
 public:
  Reader(const char* file, Error& err) : file_(file), err_(err) {}

  // Every key of t must be a schema key of `section` for plant kind m.
  Status unknown_keys(const Value& t, const char* table, const char* section, PlantModel m) {
    std::size_t n = 0;
    const SchemaKey* rows = plant_schema(n);
    std::vector<const char*> ok;
    for (std::size_t i = 0; i < n; ++i) {
      if (std::strcmp(rows[i].section, section) == 0 && schema_key_for(rows[i], m)) ok.push_back(rows[i].name);
    }
    for (std::size_t i = 0; i < t.keys.size(); ++i) {
      bool known = false;
      for (const char* k : ok) known = known || t.keys[i] == k;
      if (!known) {
        std::string list;
        for (const char* k : ok) list += (list.empty() ? "" : ", ") + std::string(k);
        return err_.set(Status::kConfigUnknownKey, "%s:%d: unknown key %s%s%s (%sexpected one of: %s)",
                        file_, t.items[i].line, table, *table ? "." : "", t.keys[i].c_str(),
                        did_you_mean(t.keys[i], ok).c_str(), list.c_str());
      }
    }
    return Status::kOk;
  }

  static Range range(const SchemaKey& k) {
    return Range{k.lo, k.hi, k.lo_open, k.hi_open, k.allow_inf, k.expected};
  }
  static std::int64_t int_lo(const SchemaKey& k) { return static_cast<std::int64_t>(k.lo); }
  static std::int64_t int_hi(const SchemaKey& k) {
    return k.hi >= 9.2e18 ? std::numeric_limits<std::int64_t>::max() : static_cast<std::int64_t>(k.hi);
  }
  static const char* what(KeyShape s) {
    switch (s) {
      case KeyShape::kPerAxis: return "axis";
      case KeyShape::kPerInput: return "input channel";
      case KeyShape::kPerOutput: return "output channel";
      case KeyShape::kPerJoint: return "joint";
      default: return "value";
    }
  }

  // The schema's default when the key is absent (keys without one leave out as it is).
  Status number(const Value& t, const char* table, const SchemaKey& k, double& out) {
    if (!std::isnan(k.default_value)) out = k.default_value;
    return number(t, table, k.name, out, range(k), k.required);
  }
  Status integer(const Value& t, const char* table, const SchemaKey& k, std::int64_t& out) {
    if (!std::isnan(k.default_value)) out = static_cast<std::int64_t>(k.default_value);
    return integer(t, table, k.name, out, int_lo(k), int_hi(k), k.expected, k.required);
  }
  Status per(const Value& t, const char* table, const SchemaKey& k, int count, double* out) {
    if (!std::isnan(k.default_value)) {
      for (int i = 0; i < count; ++i) out[i] = k.default_value;
    }
    return per(t, table, k.name, count, what(k.shape), out, range(k));
  }
  Status per_int(const Value& t, const char* table, const SchemaKey& k, int count, int* out) {
    for (int i = 0; i < count; ++i) out[i] = static_cast<int>(k.default_value);
    return per_int(t, table, k.name, count, what(k.shape), out, int_lo(k), int_hi(k), k.expected);
  }
  Status pair(const Value& t, const char* table, const SchemaKey& k, double* out) {
    out[0] = out[1] = k.default_value;
    const Value* v = t.find(k.name);
    return v ? fixed_array(*v, table, k.name, 2, out, range(k)) : Status::kOk;
  }
  Status boolean(const Value& t, const char* table, const SchemaKey& k, bool& out) {
    return boolean(t, table, k.name, out);
  }
  // Index into the row's choices; unchanged when absent.
  Status choice(const Value& t, const char* table, const SchemaKey& k, int& out) {
    std::vector<std::string> words;
    for (const char* p = k.choices; *p;) {
      const char* e = std::strchr(p, ' ');
      if (e == nullptr) e = p + std::strlen(p);
      words.emplace_back(p, e);
      p = *e ? e + 1 : e;
    }
    std::vector<const char*> list;
    for (const std::string& w : words) list.push_back(w.c_str());
    return choice(t, table, k.name, list, out, k.required);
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
                const std::vector<const char*>& choices, int& out, bool required = false) {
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

const SchemaKey& row(const char* section, const char* name) { return *schema_key(section, name); }

Status read_reaction(Reader& rd, const Value& t, const char* key, Reaction& out) {
  int i = -1;
  if (rd.choice(t, "faults", row("faults", key), i) != Status::kOk) return rd.err().status;
  if (i >= 0) out = static_cast<Reaction>(i + 1);
  return Status::kOk;
}

// x0 for a linear kind: n numbers for every axis, or `axes` arrays of n.
Status read_x0(Reader& rd, const Value& plant, int axes, int n, double (*x0)[kMaxStates]) {
  Error& err = rd.err();
  const Range r = Reader::range(row("plant", "x0"));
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
      LQ_TRY(rd.fixed_array(v->items[static_cast<std::size_t>(j)], "plant", key, n, x0[j], r));
    }
    return Status::kOk;
  }
  LQ_TRY(rd.fixed_array(*v, "plant", "x0", n, x0[0], r));
  for (int j = 1; j < axes; ++j) {
    for (int i = 0; i < n; ++i) x0[j][i] = x0[0][i];
  }
  return Status::kOk;
}

// plant.kind = "urdf": the exported model (checked by urdf_model_read, its refusals naming
// plant.model[joint] and the field), its joints' initial state and limits, the card's channels.
Status read_urdf(Reader& rd, const Value& plant, RunConfig& cfg) {
  Error& err = rd.err();
  HardwareParams& hw = cfg.hardware;
  hw.kind = PlantKind::kUrdf;
  UrdfPlantParams& u = hw.urdf;
  const SchemaKey& mk = row("plant", "model");
  const Value* v = plant.find("model");
  if (v == nullptr) return rd.missing("plant", "model", mk.expected);
  constexpr int kMost = static_cast<int>(urdf_model_values(kMaxUrdfJoints));
  const int count = v->type == Type::kArray ? static_cast<int>(v->items.size()) : 0;
  if (count < kUrdfHeaderValues + kUrdfJointValues || count > kMost) {
    return err.set(v->type == Type::kArray ? Status::kConfigRange : Status::kConfigType,
                   "%s:%d: plant.model has %d values, expected %s", rd.file(), v->line, count, mk.expected);
  }
  double values[kMost];
  LQ_TRY(rd.fixed_array(*v, "plant", "model", count, values, Reader::range(mk)));
  Error inner;
  if (urdf_model_read(values, count, u.model, inner, "plant.model") != Status::kOk) {
    return err.set(Status::kConfigRange, "%s:%d: %s", rd.file(), v->line, inner.message);
  }
  const int nv = u.model.nv;
  std::int64_t axes = nv;
  LQ_TRY(rd.integer(plant, "plant", "axes", axes, 1, nv,
                    nv > 3 ? "the model's joint count (joint space) or 1..3 (task space)"
                           : "1..the model's joint count"));
  if (axes > 3 && axes != nv) {
    return err.set(Status::kConfigRange, "%s:%d: plant.axes = %lld, expected %d (one per joint) or 1..3 (task axes)",
                   rd.file(), plant.find("axes")->line, static_cast<long long>(axes), nv);
  }
  cfg.axes = static_cast<int>(axes);
  LQ_TRY(rd.number(plant, "plant", row("plant", "coulomb_velocity"), u.coulomb_velocity));
  LQ_TRY(rd.number(plant, "plant", row("plant", "sub_rate"), u.sub_rate));
  LQ_TRY(rd.per(plant, "plant", row("plant", "tau_max"), nv, u.tau_max));
  for (const char* key : {"q0", "qd0"}) {
    double* out = key[1] == '0' ? u.q0 : u.qd0;
    for (int i = 0; i < nv; ++i) out[i] = 0.0;
    const Value* jv = plant.find(key);
    if (jv != nullptr) LQ_TRY(rd.fixed_array(*jv, "plant", key, nv, out, Reader::range(row("plant", key))));
  }
  cfg.states = 2 * nv;
  cfg.inputs = 1;
  cfg.outputs = 1;
  ControllerOptions& c = cfg.controller;
  c.source = FeedbackSource::kArmKinematics;
  c.input_channels = 2 * nv;
  c.output_channels = nv;
  c.map_rows = 1;
  c.map_cols = 2;
  c.output_map[0][0] = 1.0;
  return Status::kOk;
}

Status read_plant(Reader& rd, const Value& plant, RunConfig& cfg) {
  Error& err = rd.err();
  int kind = -1;
  LQ_TRY(rd.choice(plant, "plant", row("plant", "kind"), kind));
  const PlantModel model = static_cast<PlantModel>(kind);
  cfg.model = model;
  cfg.kind = plant_model_name(model);
  const bool arm = model == PlantModel::kTwoLinkArm;
  LQ_TRY(rd.unknown_keys(plant, "plant", "plant", model));
  LQ_TRY(rd.boolean(plant, "plant", row("plant", "model_mismatch"), cfg.model_mismatch));
  if (model == PlantModel::kUrdf) return read_urdf(rd, plant, cfg);
  std::int64_t axes = arm ? 2 : 1;
  LQ_TRY(rd.integer(plant, "plant", "axes", axes, arm ? 2 : 1, arm ? 2 : kMaxAxes,
                    arm ? "2 (the two-link arm has two task axes)" : row("plant", "axes").expected));
  cfg.axes = static_cast<int>(axes);
  const int J = cfg.axes;
  HardwareParams& hw = cfg.hardware;
  ControllerOptions& c = cfg.controller;

  if (arm) {
    hw.kind = PlantKind::kArm;
    ArmPlantParams& a = hw.arm;
    ArmParams& m = a.arm;
    struct Field {
      const char* key;
      double* out;
    };
    const Field fields[] = {{"l1", &m.l1},   {"l2", &m.l2},   {"m1", &m.m1},
                            {"m2", &m.m2},   {"lc1", &m.lc1}, {"lc2", &m.lc2},
                            {"I1", &m.I1},   {"I2", &m.I2},   {"g", &m.g},
                            {"payload", &m.payload}, {"coulomb_velocity", &m.coulomb_velocity},
                            {"sub_rate", &a.sub_rate}};
    for (const Field& f : fields) LQ_TRY(rd.number(plant, "plant", row("plant", f.key), *f.out));
    LQ_TRY(rd.not_above(plant, "plant", "lc1", m.lc1, "l1", m.l1));
    LQ_TRY(rd.not_above(plant, "plant", "lc2", m.lc2, "l2", m.l2));
    LQ_TRY(rd.pair(plant, "plant", row("plant", "viscous"), m.viscous));
    LQ_TRY(rd.pair(plant, "plant", row("plant", "coulomb"), m.coulomb));
    LQ_TRY(rd.per(plant, "plant", row("plant", "tau_max"), 2, a.tau_max));
    LQ_TRY(rd.pair(plant, "plant", row("plant", "q0"), a.q0));
    LQ_TRY(rd.pair(plant, "plant", row("plant", "qd0"), a.qd0));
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
  LQ_TRY(rd.choice(plant, "plant", row("plant", "sense"), sense));
  const SenseMode mode = sense == 1 ? SenseMode::kState : SenseMode::kOutputs;
  cfg.sense_estimate = sense == 2;  // the card senses the outputs; x is the estimate
  LtiAxisParams axis;
  if (model == PlantModel::kHydraulic) {
    hw.kind = PlantKind::kHydraulic;
    HydraulicParams& h = hw.hydraulic;
    h.joints = J;
    h.sense = mode;
    double omega[kMaxAxes], zeta[kMaxAxes], K[kMaxAxes], vmax[kMaxAxes], asym[kMaxAxes];
    LQ_TRY(rd.per(plant, "plant", row("plant", "omega_h"), J, omega));
    LQ_TRY(rd.per(plant, "plant", row("plant", "zeta"), J, zeta));
    LQ_TRY(rd.per(plant, "plant", row("plant", "K"), J, K));
    LQ_TRY(rd.per(plant, "plant", row("plant", "v_max"), J, vmax));
    LQ_TRY(rd.per(plant, "plant", row("plant", "asymmetry"), J, asym));
    double x0[kMaxAxes][kMaxStates] = {};
    LQ_TRY(read_x0(rd, plant, J, 3, x0));
    for (int j = 0; j < J; ++j) {
      HydraulicJointParams& jp = h.joint[j];
      jp.omega_h = omega[j], jp.zeta = zeta[j], jp.K = K[j], jp.v_max = vmax[j], jp.asymmetry = asym[j];
      for (int i = 0; i < 3; ++i) jp.z0[i] = x0[j][i];
    }
    int dead[kMaxAxes];
    double fric[kMaxAxes], fric_v[kMaxAxes], w2[kMaxAxes], z2[kMaxAxes];
    LQ_TRY(rd.per_int(plant, "plant", row("plant", "dead_time"), J, dead));
    LQ_TRY(rd.per(plant, "plant", row("plant", "friction"), J, fric));
    LQ_TRY(rd.per(plant, "plant", row("plant", "friction_velocity"), J, fric_v));
    LQ_TRY(rd.per(plant, "plant", row("plant", "omega_2"), J, w2));
    LQ_TRY(rd.per(plant, "plant", row("plant", "zeta_2"), J, z2));
    for (int j = 0; j < J; ++j) {
      HydraulicJointParams& jp = h.joint[j];
      jp.dead_time = dead[j], jp.friction = fric[j], jp.friction_velocity = fric_v[j];
      jp.omega_2 = w2[j], jp.zeta_2 = z2[j];
    }
    axis = hydraulic_axis(omega[0], zeta[0], K[0]);
  } else {
    hw.kind = PlantKind::kLinear;
    LinearPlantParams& L = hw.linear;
    if (model == PlantModel::kSingleIntegrator) {
      double K[kMaxAxes];
      LQ_TRY(rd.per(plant, "plant", row("plant", "K"), J, K));
      for (int j = 0; j < J; ++j) L.axis[j] = single_integrator_axis(K[j]);
    } else if (model == PlantModel::kDoubleIntegrator) {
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
  c.map_cols = cfg.sense_estimate ? axis.n : per_axis;
  for (int i = 0; i < axis.p; ++i) {
    for (int k = 0; k < c.map_cols; ++k) {
      c.output_map[i][k] = mode == SenseMode::kState || cfg.sense_estimate ? axis.D[i][k] : (i == k ? 1.0 : 0.0);
    }
  }
  return Status::kOk;
}

// [[card.fault]] or [[card.stall]]: an array of at most kMaxFaultEvents tables (nullptr: none).
Status events(Reader& rd, const Value& card, const char* key, const Value*& out) {
  out = card.find(key);
  if (out == nullptr) return Status::kOk;
  // [[card.fault]] headers or an array of inline tables: the same TOML data.
  bool tables = out->type == Type::kArray;
  for (std::size_t i = 0; tables && i < out->items.size(); ++i) tables = out->items[i].type == Type::kTable;
  if (!tables) {
    return rd.err().set(Status::kConfigType, "%s:%d: card.%s must be [[card.%s]] tables", rd.file(),
                        out->line, key, key);
  }
  if (out->items.size() > static_cast<std::size_t>(kMaxFaultEvents)) {
    return rd.err().set(Status::kConfigRange, "%s:%d: %zu [[card.%s]] events, expected at most %d",
                        rd.file(), out->items.back().line, out->items.size(), key, kMaxFaultEvents);
  }
  return Status::kOk;
}

Status read_card(Reader& rd, const Value& card, RunConfig& cfg) {
  Error& err = rd.err();
  LQ_TRY(rd.unknown_keys(card, "card", "card", cfg.model));
  IoParams& io = cfg.hardware.io;
  const int nin = cfg.controller.input_channels, nout = cfg.controller.output_channels;
  double q[kMaxChannels], noise[kMaxChannels], lo[kMaxChannels], hi[kMaxChannels];
  double dlo[kMaxChannels], dhi[kMaxChannels];
  int bits[kMaxChannels];
  LQ_TRY(rd.per(card, "card", row("card", "adc_quantum"), nin, q));
  LQ_TRY(rd.per(card, "card", row("card", "noise_std"), nin, noise));
  LQ_TRY(rd.per(card, "card", row("card", "adc_min"), nin, lo));
  LQ_TRY(rd.per(card, "card", row("card", "adc_max"), nin, hi));
  LQ_TRY(rd.per(card, "card", row("card", "dac_min"), nout, dlo));
  LQ_TRY(rd.per(card, "card", row("card", "dac_max"), nout, dhi));
  LQ_TRY(rd.per_int(card, "card", row("card", "dac_bits"), nout, bits));
  double dist[kMaxChannels];
  LQ_TRY(rd.per(card, "card", row("card", "disturbance_std"), nout, dist));
  cfg.card_rate_hz = std::numeric_limits<double>::quiet_NaN();  // default: controller.rate_hz
  LQ_TRY(rd.number(card, "card", row("card", "rate_hz"), cfg.card_rate_hz));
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
    io.out[i].disturbance_std = dist[i];
  }
  std::int64_t seed = 1;
  LQ_TRY(rd.integer(card, "card", row("card", "seed"), seed));
  io.seed = static_cast<std::uint64_t>(seed);

  const Value* f = nullptr;
  LQ_TRY(events(rd, card, "fault", f));
  if (f != nullptr) {
    io.faults = static_cast<int>(f->items.size());
    for (std::size_t i = 0; i < f->items.size(); ++i) {
      const Value& e = f->items[i];
      char table[48];
      std::snprintf(table, sizeof table, "card.fault[%zu]", i);
      LQ_TRY(rd.unknown_keys(e, table, "card.fault", cfg.model));
      FaultEvent& ev = io.fault[i];
      int kind = -1;
      LQ_TRY(rd.choice(e, table, row("card.fault", "kind"), kind));
      const char* names[] = {"nan", "inf", "-inf", "value", "offset", "stale"};
      if (!parse_fault_kind(names[kind], ev.kind)) {
        return err.set(Status::kConfigRange, "%s:%d: %s.kind = \"%s\" not known to the card",
                       rd.file(), e.line, table, names[kind]);
      }
      std::int64_t x = 0;
      LQ_TRY(rd.integer(e, table, row("card.fault", "tick"), x));
      ev.first_tick = x;
      LQ_TRY(rd.integer(e, table, row("card.fault", "ticks"), x));
      ev.ticks = x;
      char text[64];
      std::snprintf(text, sizeof text, "an input channel 0..%d, or -1 for all", nin - 1);
      x = kAllChannels;
      LQ_TRY(rd.integer(e, table, "channel", x, -1, nin - 1, text));
      ev.channel = static_cast<int>(x);
      LQ_TRY(rd.number(e, table, row("card.fault", "value"), ev.value));
    }
  }
  const Value* s = nullptr;
  LQ_TRY(events(rd, card, "stall", s));
  if (s != nullptr) {
    cfg.stalls = static_cast<int>(s->items.size());
    for (std::size_t i = 0; i < s->items.size(); ++i) {
      const Value& e = s->items[i];
      char table[48];
      std::snprintf(table, sizeof table, "card.stall[%zu]", i);
      LQ_TRY(rd.unknown_keys(e, table, "card.stall", cfg.model));
      std::int64_t x = 0;
      LQ_TRY(rd.integer(e, table, row("card.stall", "tick"), x));
      cfg.stall[i].tick = x;
      LQ_TRY(rd.number(e, table, row("card.stall", "seconds"), cfg.stall[i].seconds));
    }
  }
  return Status::kOk;
}

Status read_controller(Reader& rd, const Value& t, const Value& plant, RunConfig& cfg) {
  Error& err = rd.err();
  ControllerOptions& c = cfg.controller;
  LQ_TRY(rd.unknown_keys(t, "controller", "controller", cfg.model));
  LQ_TRY(rd.number(t, "controller", row("controller", "rate_hz"), c.rate_hz));
  LQ_TRY(rd.boolean(t, "controller", row("controller", "delay"), c.delay));
  int at_end = 0;
  LQ_TRY(rd.choice(t, "controller", row("controller", "at_end"), at_end));
  c.at_end = static_cast<AtEnd>(at_end);
  LQ_TRY(rd.per(t, "controller", row("controller", "u_max"), c.output_channels, c.u_max));
  LQ_TRY(rd.per(t, "controller", row("controller", "stop_decel"), cfg.axes, c.stop_decel));
  if (std::isnan(cfg.card_rate_hz)) cfg.card_rate_hz = c.rate_hz;
  {
    const double ratio = cfg.card_rate_hz / c.rate_hz;
    if (std::fabs(ratio - std::round(ratio)) > 1e-9 * ratio || std::round(ratio) < 1.0 ||
        std::round(ratio) > kMaxEstimatorSteps) {
      const Value* rate_v = t.find("rate_hz");
      return err.set(Status::kConfigRange,
                     "%s:%d: card.rate_hz = %.17g Hz is not an integer multiple (1..%d) of controller.rate_hz = %.17g Hz",
                     rd.file(), rate_v ? rate_v->line : t.line, cfg.card_rate_hz, kMaxEstimatorSteps, c.rate_hz);
    }
    cfg.card_steps = static_cast<int>(std::round(ratio));
  }
  if (cfg.hardware.kind == PlantKind::kArm || cfg.hardware.kind == PlantKind::kUrdf) {
    const double sub = cfg.hardware.kind == PlantKind::kArm ? cfg.hardware.arm.sub_rate : cfg.hardware.urdf.sub_rate;
    const double ratio = sub / c.rate_hz;
    if (std::fabs(ratio - std::round(ratio)) > 1e-9 * ratio || std::round(ratio) < 1.0) {
      const Value* rate_v = t.find("rate_hz");
      const Value* sub_v = plant.find("sub_rate");
      char rate_text[32], sub_text[32];
      return err.set(Status::kConfigRange,
                     "%s:%d: plant.sub_rate = %s Hz is not an integer multiple of controller.rate_hz = %s Hz",
                     rd.file(), sub_v ? sub_v->line : rate_v->line,
                     written(sub_v, -1, sub, sub_text),
                     written(rate_v, -1, c.rate_hz, rate_text));
    }
  }
  return Status::kOk;
}

Status read_faults(Reader& rd, const Value& t, RunConfig& cfg) {
  Error& err = rd.err();
  ControllerOptions& c = cfg.controller;
  LQ_TRY(rd.unknown_keys(t, "faults", "faults", cfg.model));
  Reaction all = Reaction::kStop;
  LQ_TRY(read_reaction(rd, t, "reaction", all));
  c.sensor_reaction = c.dropout_reaction = c.watchdog_reaction = c.saturation_reaction =
      c.overrun_reaction = all;
  LQ_TRY(read_reaction(rd, t, "sensor_reaction", c.sensor_reaction));
  LQ_TRY(read_reaction(rd, t, "dropout_reaction", c.dropout_reaction));
  LQ_TRY(read_reaction(rd, t, "watchdog_reaction", c.watchdog_reaction));
  LQ_TRY(read_reaction(rd, t, "saturation_reaction", c.saturation_reaction));
  LQ_TRY(read_reaction(rd, t, "overrun_reaction", c.overrun_reaction));
  LQ_TRY(rd.number(t, "faults", row("faults", "post_fault_time"), c.post_fault_time));
  LQ_TRY(rd.per(t, "faults", row("faults", "sensor_limit"), c.input_channels, c.sensor_limit));
  std::int64_t x = 0;
  LQ_TRY(rd.integer(t, "faults", row("faults", "dropout_limit"), x));
  c.dropout_limit = static_cast<int>(x);
  if (t.find("watchdog_limit") != nullptr) {
    c.watchdog = true;
    LQ_TRY(rd.per(t, "faults", row("faults", "watchdog_limit"), cfg.axes, c.watchdog_limit));
  }
  if (t.find("saturation_time") != nullptr) {
    c.saturation_check = true;
    LQ_TRY(rd.number(t, "faults", row("faults", "saturation_time"), c.saturation_time));
  }
  LQ_TRY(rd.integer(t, "faults", row("faults", "overrun_limit"), x));
  c.overrun_limit = static_cast<int>(x);
  return Status::kOk;
}

// A result the run would compute from the configuration: finite and, unless zero, normal.
bool usable(double x) { return std::isfinite(x) && (x == 0.0 || std::fabs(x) >= DBL_MIN); }

// The line of the first of `keys` the table sets (its own line when none).
int line_of(const Value& t, std::initializer_list<const char*> keys) {
  for (const char* k : keys) {
    if (const Value* v = t.find(k)) return v->line;
  }
  return t.line;
}

// Every quantity derived from the configuration, computed as the run will: a non-finite or
// denormal result is refused here, naming the keys, so no NaN or Inf can reach the plant.
Status check_derived(Reader& rd, const Value& plant, const Value& card, const Value& controller,
                     const RunConfig& cfg) {
  Error& err = rd.err();
  const IoParams& io = cfg.hardware.io;
  const int nin = cfg.controller.input_channels, nout = cfg.controller.output_channels;
  for (int i = 0; i < nin; ++i) {
    const InputChannelParams& c = io.in[i];
    // The A/D divides by the quantum: the largest reading over the quantum must stay finite.
    const double span = std::fmax(std::isfinite(c.min) ? std::fabs(c.min) : 0.0,
                                  std::isfinite(c.max) ? std::fabs(c.max) : 0.0);
    if (c.quantum > 0.0 && (!usable(c.quantum) || !usable(span / c.quantum))) {
      return err.set(Status::kConfigRange,
                     "%s:%d: card.adc_quantum[%d] = %.17g with card.adc_min/adc_max = %.17g/%.17g: the A/D's "
                     "reading / quantum is %s, expected a normal quantum whose range / quantum is finite",
                     rd.file(), line_of(card, {"adc_quantum", "adc_min", "adc_max"}), i, c.quantum,
                     c.min, c.max, usable(c.quantum) ? "not finite" : "denormal");
    }
    if (c.noise_std > 0.0 && !usable(c.noise_std)) {
      return err.set(Status::kConfigRange,
                     "%s:%d: card.noise_std[%d] = %.17g is denormal, expected 0 or a normal number",
                     rd.file(), line_of(card, {"noise_std"}), i, c.noise_std);
    }
  }
  for (int i = 0; i < nout; ++i) {
    const OutputChannelParams& c = io.out[i];
    if (c.bits == 0) continue;
    const double range = c.max - c.min, lsb = range / std::ldexp(1.0, c.bits);
    if (!usable(range) || !usable(lsb)) {
      return err.set(Status::kConfigRange,
                     "%s:%d: card.dac_min[%d], dac_max[%d] = %.15g, %.15g with dac_bits[%d] = %d: the D/A "
                     "code step (dac_max - dac_min) / 2^%d = %.15g is %s, expected a finite normal number",
                     rd.file(), line_of(card, {"dac_min", "dac_max", "dac_bits"}), i, i, c.min, c.max, i,
                     c.bits, c.bits, lsb,
                     std::isfinite(lsb) && std::isfinite(range) ? "denormal" : "not finite");
    }
  }
  const double T = 1.0 / cfg.controller.rate_hz;
  const HardwareParams& hw = cfg.hardware;
  if (hw.kind == PlantKind::kUrdf) {  // the emulated arm's own checks (torque limits, sub-rate)
    UrdfPlantParams p = hw.urdf;
    p.T = T;
    auto probe = std::make_unique<UrdfPlant>();
    Error inner;
    if (probe->configure(p, inner, "plant") != Status::kOk) {
      return err.set(Status::kConfigRange, "%s:%d: %s", rd.file(), plant.line, inner.message);
    }
    return Status::kOk;
  }
  if (hw.kind == PlantKind::kArm) {
    const ArmPlantParams& a = hw.arm;
    const Vec2 q(a.q0[0], a.q0[1]), qd(a.qd0[0], a.qd0[1]);
    const Mat2 M = arm_inertia(a.arm, q);
    const Vec2 n = arm_bias(a.arm, q, qd);
    const double det = M(0, 0) * M(1, 1) - M(0, 1) * M(1, 0), h = 1.0 / a.sub_rate;
    if (!M.allFinite() || !n.allFinite() || !(det > 0.0) || !usable(det) || !usable(h)) {
      return err.set(Status::kConfigRange,
                     "%s:%d: plant.l1, l2, m1, m2, lc1, lc2, I1, I2, g, payload, q0, qd0: the arm's M(q0) "
                     "(det %.17g) or n(q0, qd0) is not finite and positive definite, expected physical "
                     "link parameters",
                     rd.file(), plant.line, det);
    }
    return Status::kOk;
  }
  // The plant is advanced by its zero-order-hold matrices over T = 1 / rate_hz.
  const int J = cfg.axes;
  for (int j = 0; j < J; ++j) {
    LtiAxisParams ax;
    if (hw.kind == PlantKind::kHydraulic) {
      const HydraulicJointParams& jp = hw.hydraulic.joint[j];
      ax = hydraulic_axis(jp.omega_h, jp.zeta, jp.K);
    } else {
      ax = hw.linear.axis[j];
    }
    StateMat A = StateMat::Zero(ax.n, ax.n), Ad;
    InputMat B = InputMat::Zero(ax.n, ax.m), Bd;
    for (int r = 0; r < ax.n; ++r) {
      for (int k = 0; k < ax.n; ++k) A(r, k) = ax.A[r][k];
      for (int k = 0; k < ax.m; ++k) B(r, k) = ax.B[r][k];
    }
    // A T and B T finite first: the matrix exponential of an infinite matrix has no answer.
    Error zerr;
    bool ok = (A * T).allFinite() && (B * T).allFinite() &&
              zoh_discretize(A, B, T, Ad, Bd, zerr) == Status::kOk;
    for (Eigen::Index r = 0; ok && r < Ad.rows(); ++r) {
      for (Eigen::Index k = 0; ok && k < Ad.cols(); ++k) ok = usable(Ad(r, k));
      for (Eigen::Index k = 0; ok && k < Bd.cols(); ++k) ok = usable(Bd(r, k));
    }
    if (!ok) {
      const char* keys = hw.kind == PlantKind::kHydraulic ? "plant.omega_h, zeta, K"
                         : cfg.model == PlantModel::kLti  ? "plant.A, B"
                                                          : "plant.K";
      return err.set(Status::kConfigRange,
                     "%s:%d: %s with controller.rate_hz = %.17g: the plant's zero-order-hold matrices "
                     "(Ad, Bd over T = 1 / rate_hz) of axis %d are not finite or are denormal, expected "
                     "physical plant parameters",
                     rd.file(), line_of(plant, {"omega_h", "K", "A", "B", "zeta"}), keys,
                     cfg.controller.rate_hz, j);
    }
  }
  (void)controller;
  return Status::kOk;
}

Status read_config(const Value& root, const char* file, RunConfig& cfg, Error& err) {
  cfg = RunConfig();
  cfg.source = file;
  Reader rd(file, err);
  static const std::vector<const char*> kSections = {"plant", "card", "controller", "faults"};
  for (std::size_t i = 0; i < root.keys.size(); ++i) {
    bool known = false;
    for (const char* k : kSections) known = known || root.keys[i] == k;
    if (!known) {
      return err.set(Status::kConfigUnknownKey,
                     "%s:%d: unknown key %s (%sexpected one of: plant, card, controller, faults)", file,
                     root.items[i].line, root.keys[i].c_str(), did_you_mean(root.keys[i], kSections).c_str());
    }
  }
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
  LQ_TRY(check_derived(rd, *plant, card ? *card : empty, *controller, cfg));
  cfg.plant_model = plant_model_text(cfg);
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

namespace {

void add_field(std::string& out, const char* name, const double* v, int count) {
  char num[40];
  bool same = true;
  for (int i = 1; i < count; ++i) same = same && v[i] == v[0];
  out += ';';
  out += name;
  out += '=';
  for (int i = 0; i < (same ? 1 : count); ++i) {
    std::snprintf(num, sizeof num, "%.17g", v[i]);
    if (i) out += ',';
    out += num;
  }
}

// Fields "name=value" of a model text, in order.
std::vector<std::pair<std::string, std::string>> model_fields(const char* text) {
  std::vector<std::pair<std::string, std::string>> out;
  std::string s(text);
  std::size_t start = 0;
  while (start <= s.size() && !s.empty()) {
    std::size_t end = s.find(';', start);
    if (end == std::string::npos) end = s.size();
    const std::string f = s.substr(start, end - start);
    const std::size_t eq = f.find('=');
    out.emplace_back(f.substr(0, eq), eq == std::string::npos ? "" : f.substr(eq + 1));
    start = end + 1;
  }
  return out;
}

// Two field values agree: the same text, or the same numbers (comma-separated) to 1e-9 relative.
bool same_value(const std::string& a, const std::string& b) {
  if (a == b) return true;
  const char* pa = a.c_str();
  const char* pb = b.c_str();
  while (true) {
    char* ea = nullptr;
    char* eb = nullptr;
    const double x = std::strtod(pa, &ea), y = std::strtod(pb, &eb);
    if (ea == pa || eb == pb || !std::isfinite(x) || !std::isfinite(y)) return false;
    if (std::fabs(x - y) > 1e-9 * std::fmax(std::fabs(x), std::fabs(y))) return false;
    if (*ea != *eb || (*ea != ',' && *ea != '\0')) return false;
    if (*ea == '\0') return true;
    pa = ea + 1;
    pb = eb + 1;
  }
}

// What the machine has beyond the model (7)-(9), only where present: a table never records
// these, so a plant with any of them needs plant.model_mismatch = true.
void add_hydraulic_mismatch(std::string& out, const HydraulicParams& h, int J) {
  double v[kMaxAxes] = {};
  bool any = false;
  for (int j = 0; j < J; ++j) any = any || h.joint[j].dead_time != 0;
  if (any) {
    for (int j = 0; j < J; ++j) v[j] = h.joint[j].dead_time;
    add_field(out, "dead_time", v, J);
  }
  any = false;
  for (int j = 0; j < J; ++j) any = any || h.joint[j].friction != 0.0;
  if (any) {
    for (int j = 0; j < J; ++j) v[j] = h.joint[j].friction;
    add_field(out, "friction", v, J);
    for (int j = 0; j < J; ++j) v[j] = h.joint[j].friction_velocity;
    add_field(out, "friction_velocity", v, J);
  }
  if (std::isfinite(h.joint[0].omega_2)) {
    for (int j = 0; j < J; ++j) v[j] = h.joint[j].omega_2;
    add_field(out, "omega_2", v, J);
    for (int j = 0; j < J; ++j) v[j] = h.joint[j].zeta_2;
    add_field(out, "zeta_2", v, J);
  }
}

}  // namespace

std::string plant_model_text(const RunConfig& cfg) {
  const HardwareParams& hw = cfg.hardware;
  const int J = cfg.axes;
  std::string out = "kind=" + cfg.kind;
  char head[96];
  std::snprintf(head, sizeof head, ";axes=%d;states=%d;T=%.17g;delay=%d", J, cfg.states,
                1.0 / cfg.controller.rate_hz, cfg.controller.delay ? 1 : 0);
  out += head;
  double v[kMaxAxes * kMaxStates * kMaxStates] = {};
  switch (cfg.model) {
    case PlantModel::kHydraulic: {
      // The valve gain for v < 0: a one-sided imperfection (the job's valve_asymmetry) leaves it
      // at the model's K; for a symmetric valve it is K.
      for (int j = 0; j < J; ++j) v[j] = hw.hydraulic.joint[j].K * (1.0 - hw.hydraulic.joint[j].asymmetry);
      add_field(out, "K", v, J);
      for (int j = 0; j < J; ++j) v[j] = hw.hydraulic.joint[j].omega_h;
      add_field(out, "omega_h", v, J);
      for (int j = 0; j < J; ++j) v[j] = hw.hydraulic.joint[j].zeta;
      add_field(out, "zeta", v, J);
      add_hydraulic_mismatch(out, hw.hydraulic, J);
      break;
    }
    case PlantModel::kSingleIntegrator:
      for (int j = 0; j < J; ++j) v[j] = hw.linear.axis[j].B[0][0];
      add_field(out, "K", v, J);
      break;
    case PlantModel::kDoubleIntegrator:
      break;
    case PlantModel::kLti: {
      const LtiAxisParams& a = hw.linear.axis[0];
      int c = 0;
      for (int r = 0; r < a.n; ++r)
        for (int k = 0; k < a.n; ++k) v[c++] = a.A[r][k];
      add_field(out, "A", v, c);
      c = 0;
      for (int r = 0; r < a.n; ++r)
        for (int k = 0; k < a.m; ++k) v[c++] = a.B[r][k];
      add_field(out, "B", v, c);
      c = 0;
      for (int r = 0; r < a.p; ++r)
        for (int k = 0; k < a.n; ++k) v[c++] = a.D[r][k];
      add_field(out, "D", v, c);
      break;
    }
    case PlantModel::kUrdf: {
      // The arm itself is compared value by value with the table's urdf_model (check_table).
      const double nv = hw.urdf.model.nv;
      add_field(out, "nv", &nv, 1);
      break;
    }
    case PlantModel::kTwoLinkArm: {
      // The model of the computed-torque law (the table's model section): no payload, friction.
      const ArmParams& m = hw.arm.arm;
      const std::pair<const char*, double> f[] = {{"l1", m.l1},   {"l2", m.l2},   {"m1", m.m1},
                                                  {"m2", m.m2},   {"lc1", m.lc1}, {"lc2", m.lc2},
                                                  {"I1", m.I1},   {"I2", m.I2},   {"g", m.g}};
      for (const auto& kv : f) add_field(out, kv.first, &kv.second, 1);
      break;
    }
  }
  return out;
}

bool plant_model_difference(const char* a, const char* b, std::string& field, std::string& va,
                            std::string& vb) {
  const auto fa = model_fields(a), fb = model_fields(b);
  const std::size_t n = fa.size() > fb.size() ? fa.size() : fb.size();
  for (std::size_t i = 0; i < n; ++i) {
    if (i < fa.size() && i < fb.size() && fa[i].first == fb[i].first) {
      if (same_value(fa[i].second, fb[i].second)) continue;
      field = fa[i].first, va = fa[i].second, vb = fb[i].second;
      return true;
    }
    field = i < fa.size() ? fa[i].first : fb[i].first;
    const std::string& name = field;
    va = vb = "(none)";
    for (const auto& f : fa) if (f.first == name) va = f.second;
    for (const auto& f : fb) if (f.first == name) vb = f.second;
    return true;
  }
  return false;
}

std::string plant_model_log_lines(const RunConfig& cfg, const Table& table) {
  if (!cfg.model_mismatch) return "";
  const std::string tm(table.plant_model());
  return std::string("# model_mismatch = true: the tables' plant model and the plant run differ\n") +
         "# tables plant_model: " + (tm.empty() ? "(none recorded)" : tm) + "\n" +
         "# plant plant_model: " + cfg.plant_model + "\n";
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
  const bool urdf = cfg.hardware.kind == PlantKind::kUrdf, ut = table.law() == Law::kUrdfTorque;
  if (urdf != ut) {
    return err.set(Status::kTableExpectMismatch,
                   "%s: law %s cannot drive plant.kind = \"%s\" (%s: expected %s)", table_name,
                   law_name(table.law()), cfg.kind.c_str(), cfg.source.c_str(),
                   urdf ? "a urdf_torque table" : "another law; urdf_torque needs plant.kind = \"urdf\"");
  }
  if (ut && !cfg.model_mismatch) {  // the controller's arm is the emulated one, value for value
    double mine[urdf_model_values(kMaxUrdfJoints)];
    urdf_model_write(cfg.hardware.urdf.model, mine);
    const std::int64_t n = urdf_model_values(cfg.hardware.urdf.model.nv);
    const TableRow tv = table.urdf_model();
    if (table.urdf_values() != n) {
      return err.set(Status::kTableExpectMismatch, "%s: computed for an arm of %lld joints, but %s has %d",
                     table_name, static_cast<long long>(table.model_size() - kUrdfLawParams), cfg.source.c_str(),
                     cfg.hardware.urdf.model.nv);
    }
    for (std::int64_t i = 0; i < n; ++i) {
      if (tv[i] != mine[i]) {
        return err.set(Status::kTableExpectMismatch,
                       "%s: computed for another arm: urdf_model[%lld] = %.17g, but %s has plant.model[%lld] = "
                       "%.17g: regenerate the tables for this arm, or set [plant] model_mismatch = true",
                       table_name, static_cast<long long>(i), tv[i], cfg.source.c_str(),
                       static_cast<long long>(i), mine[i]);
      }
    }
  }
  if (ct && table.model_size() != kArmModelParams) {
    return err.set(Status::kTableExpectMismatch, "%s: computed_torque table has %d model values, expected %d (l1, l2, m1, m2, lc1, lc2, I1, I2, g)",
                   table_name, table.model_size(), kArmModelParams);
  }
  // The estimator's laws: law 8 needs plant.sense = "estimate", law 9 the outputs, and the card
  // must sample at the estimator's rate; without an estimator the card runs at the control rate.
  const bool est8 = table.law() == Law::kLqEstimated;
  if (est8 != cfg.sense_estimate) {
    return err.set(Status::kTableExpectMismatch, "%s: law %s %s plant.sense = \"estimate\" (%s)", table_name,
                   law_name(table.law()), est8 ? "needs" : "cannot run with", cfg.source.c_str());
  }
  const int steps = table.has_estimator() ? table.est_steps() : 1;
  if (steps != cfg.card_steps) {
    return err.set(Status::kTableExpectMismatch,
                   "%s: %s card samples per control tick (est_period %.17g s), but %s has card.rate_hz = %.17g Hz "
                   "= %d x controller.rate_hz: set card.rate_hz = %.17g",
                   table_name, table.has_estimator() ? "the estimator needs" : "a table without an estimator reads 1 of the",
                   table.has_estimator() ? table.est_period() : table.period(), cfg.source.c_str(), cfg.card_rate_hz,
                   cfg.card_steps, static_cast<double>(steps) * cfg.controller.rate_hz);
  }
  if (table.feedback() != cfg.controller.map_cols || table.outputs() != cfg.controller.map_rows ||
      table.axes() != cfg.axes || table.inputs() != cfg.inputs) {
    return err.set(Status::kTableExpectMismatch,
                   "%s: %d axes with feedback %d, inputs %d, outputs %d; %s (plant.sense) expects %d axes with feedback %d, inputs %d, outputs %d",
                   table_name, table.axes(), table.feedback(), table.inputs(), table.outputs(),
                   cfg.source.c_str(), cfg.axes, cfg.controller.map_cols, cfg.inputs, cfg.outputs);
  }
  // Tables without the section (format 1.0) carry no model to compare.
  std::string field, tv, cv;
  const std::string tm(table.plant_model());
  if (!tm.empty() && !cfg.model_mismatch &&
      plant_model_difference(tm.c_str(), cfg.plant_model.c_str(), field, tv, cv)) {
    return err.set(Status::kTableExpectMismatch,
                   "%.100s: computed for plant %.40s = %.40s, but %.100s has %.40s = %.40s: regenerate the tables "
                   "for this plant, or set [plant] model_mismatch = true",
                   table_name, field.c_str(), tv.c_str(), cfg.source.c_str(), field.c_str(), cv.c_str());
  }
  return Status::kOk;
}

}  // namespace lqtrack

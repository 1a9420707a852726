// Controller, TOML reader, PLANT.toml reader, run log and HIL loop. Expected values are worked
// out here from the control law (docs/table-format.md), the paper's closed forms ((45): the P loop's ramp
// error) and the rigid-body equation (1); none comes from an earlier run of this code. The tables
// are written at test time by the Python writer (lqtrack.tables.write_tables) into
// $LQTRACK_TABLE_FIXTURES; tests/test_cpp_unit.py gives the values each one holds.
#include <unistd.h>

#include <Eigen/Cholesky>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "lqtrack/arm_model.hpp"
#include "lqtrack/config.hpp"
#include "lqtrack/controller.hpp"
#include "lqtrack/hil.hpp"
#include "lqtrack/run_log.hpp"
#include "lqtrack/table.hpp"
#include "lqtrack/table_file.hpp"
#include "lqtrack/toml.hpp"
#include "check.hpp"

using namespace lqtrack;  // a test's main file, not a header

namespace {

using lqtrack::test::check;
using lqtrack::test::check_close;
using lqtrack::test::check_msg;

bool contains(const char* s, const char* part) { return std::strstr(s, part) != nullptr; }

// A card whose samples the test sets and whose writes it records.
class ScriptCard : public IoCard {
 public:
  ScriptCard(int nin, int nout) : nin_(nin), nout_(nout) {}
  int input_channels() const override { return nin_; }
  int output_channels() const override { return nout_; }
  bool read(double* y) override {
    for (int i = 0; i < nin_; ++i) y[i] = y_[i];
    return fresh;
  }
  void write(const double* u) override {
    for (int i = 0; i < nout_; ++i) out[i] = u[i];
    ++writes;
  }
  double y_[kMaxChannels] = {};
  double out[kMaxChannels] = {};
  bool fresh = true;
  int writes = 0;

 private:
  int nin_, nout_;
};

ControllerOptions channel_options(int J, int nf, int m, int p) {
  ControllerOptions o;
  o.rate_hz = 100.0;
  o.source = FeedbackSource::kChannels;
  o.input_channels = J * nf;
  o.output_channels = J * m;
  o.map_rows = p;
  o.map_cols = nf;
  for (int i = 0; i < p; ++i) o.output_map[i][i] = 1.0;
  return o;
}

std::string fixture(const char* name) {
  const char* dir = std::getenv("LQTRACK_TABLE_FIXTURES");
  return std::string(dir ? dir : ".") + "/" + name;
}

// Maps the fixture table `name`; the view f.table() lives as long as f.
bool load(TableFile& f, const char* name) {
  const std::string path = fixture(name);
  Error err;
  if (f.load(path.c_str(), TableExpect{}, err) != Status::kOk) {
    std::fprintf(stderr, "table refused: %s\n", err.message);
    return false;
  }
  return true;
}

// The fixture holds the reference the expected values below are worked out from (J = 1).
bool holds_reference(const Table& t, const std::vector<double>& r) {
  if (!t.loaded() || t.samples() != static_cast<std::int64_t>(r.size())) return false;
  for (std::int64_t k = 0; k < t.samples(); ++k) {
    if (t.r(k)[0] != r[static_cast<std::size_t>(k)]) return false;
  }
  return true;
}

std::vector<double> ramp(std::int64_t N, int J, double slope, double T) {
  std::vector<double> r(static_cast<std::size_t>(N * J));
  for (std::int64_t k = 0; k < N; ++k) {
    for (int j = 0; j < J; ++j) r[static_cast<std::size_t>(k * J + j)] = slope * (j + 1) * static_cast<double>(k) * T;
  }
  return r;
}

std::string temp_dir() {
  char tmpl[] = "/tmp/lqtrack-ctltest-XXXXXX";
  const char* d = mkdtemp(tmpl);
  return d ? d : "/tmp";
}

// ---------------------------------------------------------------------------------------------

void test_toml() {
  const char* text =
      "# comment\n"
      "top = 1\n"
      "[a]\n"
      "s = \"x\\ty\"   # trailing comment\n"
      "lit = 'c:\\path'\n"
      "i = -1_000\n"
      "f = 6.5e-1\n"
      "inf_ = -inf\n"
      "flag = true\n"
      "arr = [\n  [1, 2.5],\n  [3, 4,],  # comment in an array\n]\n"
      "[a.b]\n"
      "x = 0\n"
      "[[ev]]\n"
      "k = 1\n"
      "[[ev]]\n"
      "k = 2\n";
  toml::Value root;
  Error err;
  check(toml::parse(text, std::strlen(text), "t.toml", root, err) == Status::kOk, "toml: parses");
  const toml::Value* a = root.find("a");
  check(a && a->type == toml::Type::kTable, "toml: [a] is a table");
  if (a) {
    check(a->find("s") && a->find("s")->str == "x\ty", "toml: basic string with escape");
    check(a->find("lit") && a->find("lit")->str == "c:\\path", "toml: literal string keeps backslash");
    check(a->find("i") && a->find("i")->integer == -1000, "toml: integer with underscore");
    check(a->find("f") && a->find("f")->number == 0.65, "toml: float with exponent");
    check(a->find("inf_") && a->find("inf_")->number == -std::numeric_limits<double>::infinity(), "toml: -inf");
    check(a->find("flag") && a->find("flag")->boolean, "toml: boolean");
    const toml::Value* arr = a->find("arr");
    check(arr && arr->items.size() == 2 && arr->items[1].items.size() == 2 &&
              arr->items[0].items[1].number == 2.5 && arr->items[1].line == 12,
          "toml: nested multi-line array with trailing comma, line numbers");
    check(a->find("flag") != nullptr && a->find("flag")->line == 9, "toml: value line");
    check(a->find("b") && a->find("b")->type == toml::Type::kTable && a->find("b")->find("x"), "toml: [a.b] sub-table");
  }
  const toml::Value* ev = root.find("ev");
  check(ev && ev->array_of_tables && ev->items.size() == 2 && ev->items[1].find("k")->integer == 2,
        "toml: [[array of tables]]");

  struct Bad {
    const char* text;
    const char* part;
  } bad[] = {
      {"a = 1\na = 2\n", "t.toml:2: key a defined twice (first at line 1)"},
      {"a = {x = 1,}\n", "t.toml:1: trailing comma in an inline table"},  // {x = 1} is read now
      {"a = \"open\n", "t.toml:1: unterminated string"},
      {"a = 012\n", "'012'"},
      {"a = 0x1F\n", "hexadecimal"},
      {"a = 1979-05-27\n", "dates and times"},
      {"a = 1\na.b = 1\n", "t.toml:2: key a: a is already defined as integer"},  // a.b = 1 is read now
      {"\"q\" = 1\n", "quoted keys"},
      {"[t]\n[t]\n", "t.toml:2: table [t] defined twice"},
      {"x = 1\n\n[x]\n", "t.toml:3: [x] but x is already a integer"},
      {"a = [1, 2\n", "unterminated array"},
      {"a = 1 2\n", "t.toml:1: unexpected '2'"},
      {"a = \"\xff\"\n", "t.toml:1: not valid UTF-8"},
      {"a = 1e999\n", "float out of range"},
      {"a = 99999999999999999999\n", "64-bit range"},
      {"a =\n", "expected a value"},
      {"= 1\n", "t.toml:1: unexpected '='"},
      {"a = \"\"\"x\"\"\"\n", "multi-line strings"},
      {"a = 1__0\n", "'1__0'"},
  };
  for (const Bad& b : bad) {
    toml::Value r;
    Error e;
    check(toml::parse(b.text, std::strlen(b.text), "t.toml", r, e) == Status::kConfigSyntax, b.text);
    check_msg(e, b.part, b.text);
  }
  toml::Value r;
  Error e;
  check(toml::parse_file("/nonexistent/plant.toml", r, e) == Status::kConfigIo, "toml: missing file");
  check_msg(e, "/nonexistent/plant.toml: cannot open", "toml: missing file message");
}

// ---------------------------------------------------------------------------------------------

void test_config() {
  const char* text =
      "[plant]\n"
      "kind = \"hydraulic\"\n"
      "axes = 3\n"
      "omega_h = [60.0, 70.0, 80.0]\n"
      "zeta = 0.4\n"
      "K = 2\n"
      "v_max = inf\n"
      "sense = \"state\"\n"
      "x0 = [0.1, 0.0, 0.0]\n"
      "[card]\n"
      "adc_quantum = 1e-4\n"
      "dac_min = -10\n"
      "dac_max = 10\n"
      "dac_bits = 12\n"
      "seed = 7\n"
      "[[card.fault]]\n"
      "kind = \"stale\"\n"
      "tick = 5\n"
      "ticks = 3\n"
      "[controller]\n"
      "rate_hz = 100\n"
      "delay = true\n"
      "at_end = \"repeat\"\n"
      "u_max = [1, 2, 3]\n"
      "[faults]\n"
      "reaction = \"hold\"\n"
      "sensor_reaction = \"zero\"\n"
      "watchdog_limit = 0.1\n"
      "saturation_time = 0.2\n"
      "dropout_limit = 2\n";
  auto cfg = std::make_unique<RunConfig>();
  Error err;
  check(load_config_text(text, std::strlen(text), "p.toml", *cfg, err) == Status::kOk, "config: parses");
  if (err.status != Status::kOk) std::fprintf(stderr, "  %s\n", err.message);
  const HydraulicParams& h = cfg->hardware.hydraulic;
  check(cfg->hardware.kind == PlantKind::kHydraulic && h.joints == 3, "config: hydraulic, 3 joints");
  check(h.joint[1].omega_h == 70.0 && h.joint[2].zeta == 0.4 && h.joint[0].K == 2.0, "config: per-axis values");
  check(std::isinf(h.joint[0].v_max) && h.joint[2].z0[0] == 0.1, "config: inf and x0 for every axis");
  check(h.sense == SenseMode::kState && cfg->controller.input_channels == 9 &&
            cfg->controller.output_channels == 3 && cfg->controller.map_rows == 1 &&
            cfg->controller.map_cols == 3 && cfg->controller.output_map[0][0] == 1.0 &&
            cfg->controller.output_map[0][1] == 0.0,
        "config: state sensing gives 9 inputs and the output map D = [1 0 0]");
  const IoParams& io = cfg->hardware.io;
  check(io.in[8].quantum == 1e-4 && io.out[2].bits == 12 && io.out[0].min == -10.0 && io.seed == 7,
        "config: card values");
  check(io.faults == 1 && io.fault[0].kind == FaultKind::kStale && io.fault[0].first_tick == 5 &&
            io.fault[0].ticks == 3 && io.fault[0].channel == kAllChannels,
        "config: fault event");
  const ControllerOptions& c = cfg->controller;
  check(c.delay && c.at_end == AtEnd::kRepeat && c.u_max[1] == 2.0, "config: controller options");
  check(c.sensor_reaction == Reaction::kZero && c.dropout_reaction == Reaction::kHold &&
            c.watchdog && c.watchdog_limit[2] == 0.1 && c.saturation_check && c.saturation_time == 0.2 &&
            c.dropout_limit == 2,
        "config: fault options");
  const TableExpect e = table_expect(*cfg);
  check(e.axes == 3 && e.feedback == 3 && e.inputs == 1 && e.outputs == 1 && e.need_trajectory &&
            std::fabs(e.period - 0.01) < 1e-18,
        "config: table expectation");

  struct Bad {
    const char* text;
    Status status;
    const char* part;
  } bad[] = {
      {"[plant]\nkind = \"hydraulic\"\nzeta = -0.3\n[controller]\nrate_hz = 100\n", Status::kConfigRange,
       "p.toml:3: plant.zeta = -0.3, expected a finite number > 0"},
      {"[plant]\nkind = \"hydraulic\"\n[controller]\nrate = 100\n", Status::kConfigUnknownKey,
       "p.toml:4: unknown key controller.rate (expected one of: rate_hz"},
      {"[plant]\nkind = \"hydraulic\"\n[controller]\n", Status::kConfigMissingKey,
       "p.toml: missing key controller.rate_hz"},
      {"[controller]\nrate_hz = 100\n", Status::kConfigMissingKey, "missing key plant.kind"},
      {"[plant]\nkind = \"robot\"\n", Status::kConfigRange, "p.toml:2: plant.kind = \"robot\", expected one of"},
      {"[plant]\nkind = 3\n", Status::kConfigType, "p.toml:2: plant.kind is an integer"},
      {"[plant]\nkind = \"hydraulic\"\naxes = 3\nomega_h = [1, 2]\n[controller]\nrate_hz = 100\n",
       Status::kConfigRange, "p.toml:4: plant.omega_h has 2 values, expected one value or an array of 3"},
      {"[plant]\nkind = \"hydraulic\"\naxes = 9\n", Status::kConfigRange, "plant.axes = 9, expected an integer 1..8"},
      {"[plant]\nkind = \"hydraulic\"\nomega_h = \"fast\"\n", Status::kConfigType, "plant.omega_h is a string"},
      {"[plant]\nkind = \"hydraulic\"\nzeta = nan\n", Status::kConfigRange, "plant.zeta = nan"},
      {"[plant]\nkind = \"hydraulic\"\n[controller]\nrate_hz = 0\n", Status::kConfigRange,
       "p.toml:4: controller.rate_hz = 0"},
      {"[plant]\nkind = \"hydraulic\"\n[controller]\nrate_hz = 100\ndelay = 1\n", Status::kConfigType,
       "p.toml:5: controller.delay is an integer, expected true or false"},
      {"[plant]\nkind = \"hydraulic\"\n[controller]\nrate_hz = 100\n[faults]\nreaction = \"panic\"\n",
       Status::kConfigRange, "p.toml:6: faults.reaction = \"panic\""},
      {"[plant]\nkind = \"hydraulic\"\n[card]\nseed = -1\n", Status::kConfigRange, "p.toml:4: card.seed = -1"},
      {"[plant]\nkind = \"hydraulic\"\n[[card.fault]]\nkind = \"nan\"\n", Status::kConfigMissingKey,
       "missing key card.fault[0].tick"},
      {"[plant]\nkind = \"hydraulic\"\n[[card.fault]]\nkind = \"nan\"\ntick = 1\nchannel = 1\n",
       Status::kConfigRange, "p.toml:6: card.fault[0].channel = 1, expected an input channel 0..0"},
      {"[plant]\nkind = \"hydraulic\"\n[card]\ndac_bits = 8\n", Status::kConfigRange, "needs a finite card.dac_min"},
      {"[plant]\nkind = \"lti\"\nA = [[0, 1], [0]]\n", Status::kConfigRange, "plant.A row 1 has 1 columns"},
      {"[plant]\nkind = \"two_link_arm\"\naxes = 3\n", Status::kConfigRange, "plant.axes = 3, expected 2"},
      {"[plant]\nkind = \"two_link_arm\"\nsub_rate = 1050\n[controller]\nrate_hz = 100\n", Status::kConfigRange,
       "plant.sub_rate = 1050 Hz is not an integer multiple"},
      {"plant = 1\n", Status::kConfigType, "p.toml:1: plant is an integer, expected a [plant] table"},
      {"[plant]\nkind = \"double_integrator\"\nK = 1\n", Status::kConfigUnknownKey, "unknown key plant.K"},
  };
  for (const Bad& b : bad) {
    auto c2 = std::make_unique<RunConfig>();
    Error e2;
    const Status s = load_config_text(b.text, std::strlen(b.text), "p.toml", *c2, e2);
    check(s == b.status, b.part);
    check_msg(e2, b.part, b.part);
  }
}

// ---------------------------------------------------------------------------------------------

void test_p_law_and_velocity_term() {
  // (46): u = -Kp y + Kp r + Kv (r_k - r_{k-1}) / T, r_{-1} := r_0.
  const double T = 0.01, Kp = 2.0, Kv = 0.5;
  const std::int64_t N = 5;
  std::vector<double> r = {0.0, 0.01, 0.03, 0.06, 0.10};
  TableFile f;
  check(load(f, "controller_p_velocity.lqt"), "p-law table loads");
  const Table& t = f.table();
  check(holds_reference(t, r), "p-law table: the reference r");
  ScriptCard card(1, 1);
  ControllerOptions o = channel_options(1, 1, 1, 1);
  Controller c;
  Error err;
  check(c.configure(o, t, card, err) == Status::kOk, "p-law configure");
  const double y = 0.3;
  card.y_[0] = y;
  for (std::int64_t k = 0; k < N; ++k) {
    c.tick();
    const double rp = k > 0 ? r[static_cast<std::size_t>(k - 1)] : r[0];
    const double rk = r[static_cast<std::size_t>(k)];
    const double expect = -Kp * y + Kp * rk + Kv * (rk - rp) / T;
    check_close(card.out[0], expect, 1e-14, "p-law output (46)");
    check_close(c.status().t, static_cast<double>(k) * T, 0.0, "tick time t0 + k T");
  }
  // at_end = hold: the last row keeps running, no velocity term.
  c.tick();
  check_close(card.out[0], -Kp * y + Kp * r[4], 1e-14, "at_end hold: last reference, no velocity term");
  check(c.status().beyond_table && !c.faulted(), "at_end hold: beyond the table, no fault");
  // a stream attached after configure would be ignored by the tick configure chose: refused
  double ring[4];
  ReferenceStream stream;
  check(stream.init(ring, 4, 1, err) == Status::kOk && stream.push(&r[0]), "a reference stream");
  check(c.attach_reference(&stream, err) == Status::kUsage,
        "attach_reference after configure is a usage error");
}

void test_delay_limits_repeat() {
  const double T = 0.01, Kp = 4.0;
  const std::int64_t N = 4;
  std::vector<double> r = {1.0, 2.0, 3.0, 4.0};
  TableFile f;
  check(load(f, "controller_repeat.lqt"), "repeat table loads");
  const Table& t = f.table();
  check(holds_reference(t, r), "repeat table: the reference r");
  ScriptCard card(1, 1);
  ControllerOptions o = channel_options(1, 1, 1, 1);
  o.delay = true;
  o.at_end = AtEnd::kRepeat;
  o.u_max[0] = 10.0;
  Controller c;
  Error err;
  check(c.configure(o, t, card, err) == Status::kOk, "repeat configure");
  card.y_[0] = 0.0;
  double computed_prev = 0.0;
  for (std::int64_t k = 0; k < 9; ++k) {
    c.tick();
    const std::int64_t row = k % N, prev = k == 0 ? 0 : (k - 1) % N;
    double u = Kp * r[static_cast<std::size_t>(row)] + 0.25 * (r[static_cast<std::size_t>(row)] - r[static_cast<std::size_t>(prev)]) / T;
    u = std::fmin(10.0, std::fmax(-10.0, u));
    check_close(c.outputs()[0], u, 1e-12, "repeat: row k mod N, velocity across the wrap, limited to u_max");
    check_close(card.out[0], computed_prev, 1e-12, "delay: the card gets the previous tick's output");
    computed_prev = u;
  }
  check(c.status().saturated == (std::fabs(Kp * r[0] + 0.25 * (r[0] - r[3]) / T) > 10.0), "saturated flag");
}

void test_state_feedback_with_uff_and_per_sample_gains() {
  // lq_discrete: J = 2 axes, n = nf = 2, m = 1, p = 1, G per sample, u = G_k x + u_ff_k.
  // The fixture's G (Ng = 3, J = 2, m = 1, nf = 2) and u_ff (N = 3, J = 2, m = 1); F = Kv = 0.
  const std::vector<double> G_table = {-1, -2, -3, -4, -5, -6, -7, -8, -9, -10, -11, -12};
  const std::vector<double> u_ff = {0.5, 0.6, 0.7, 0.8, 0.9, 1.0};
  TableFile f;
  check(load(f, "controller_state_feedback.lqt"), "state-feedback table loads");
  const Table& t = f.table();
  check(t.per_sample_gains() && t.samples() == 3 && t.G(2)[3] == G_table[11] && t.u_ff(2)[1] == u_ff[5],
        "state-feedback table: per-sample G and u_ff");
  ScriptCard card(4, 2);
  ControllerOptions o = channel_options(2, 2, 1, 1);
  Controller c;
  Error err;
  check(c.configure(o, t, card, err) == Status::kOk, "state-feedback configure");
  const double x[4] = {0.1, -0.2, 0.3, 0.05};
  for (int i = 0; i < 4; ++i) card.y_[i] = x[i];
  for (int k = 0; k < 3; ++k) {
    c.tick();
    for (int j = 0; j < 2; ++j) {
      const double* G = &G_table[static_cast<std::size_t>(k * 4 + j * 2)];
      const double u = G[0] * x[j * 2] + G[1] * x[j * 2 + 1] + u_ff[static_cast<std::size_t>(k * 2 + j)];
      check_close(card.out[j], u, 1e-14, "u = G_k x + u_ff_k per axis");
      check_close(c.measured()[j], x[j * 2], 0.0, "y = D x = position");
    }
  }
}

void test_faults_zero_hold_stop() {
  const double T = 0.01, Kp = 5.0;
  const std::int64_t N = 100;
  const double v = 0.5;
  std::vector<double> r = ramp(N, 1, v, T);
  TableFile f;
  check(load(f, "controller_faults.lqt"), "fault table loads");
  const Table& t = f.table();
  check(holds_reference(t, r), "fault table: the reference r");

  {  // Sensor NaN, reaction zero.
    ScriptCard card(1, 1);
    ControllerOptions o = channel_options(1, 1, 1, 1);
    o.sensor_reaction = Reaction::kZero;
    Controller c;
    Error err;
    c.configure(o, t, card, err);
    card.y_[0] = 0.0;
    for (int k = 0; k < 10; ++k) c.tick();
    card.y_[0] = std::numeric_limits<double>::quiet_NaN();
    c.tick();
    check(c.status().fault == Status::kFaultSensor && c.status().fault_tick == 10 &&
              c.status().reaction == Reaction::kZero && card.out[0] == 0.0,
          "sensor NaN: fault at its tick, output 0");
    card.y_[0] = 0.0;
    c.tick();
    check(card.out[0] == 0.0, "zero reaction stays at 0");
    char msg[400];
    c.describe_fault(msg, sizeof msg);
    check(contains(msg, "fault at tick 10 (t = 0.100000 s): sensor fault") && contains(msg, "reaction: zero"),
          "describe_fault text");
  }
  {  // Out-of-range sensor, reaction hold at the last good position.
    ScriptCard card(1, 1);
    ControllerOptions o = channel_options(1, 1, 1, 1);
    o.sensor_limit[0] = 2.0;
    o.sensor_reaction = Reaction::kHold;
    Controller c;
    Error err;
    c.configure(o, t, card, err);
    card.y_[0] = 0.04;
    for (int k = 0; k < 10; ++k) c.tick();
    card.y_[0] = 3.0;
    c.tick();
    check(c.status().fault == Status::kFaultSensor && card.out[0] == 0.0,
          "hold after a sensor fault: the bad sample's tick writes 0");
    card.y_[0] = 0.05;
    c.tick();
    check_close(card.out[0], -Kp * (0.05 - 0.04), 1e-14, "hold: u = G0 (y - y_hold), y_hold the last good sample");
    check_close(c.reference()[0], 0.04, 0.0, "hold: logged reference is the held position");
    check_close(c.feedforward()[0], 0.0, 0.0, "hold: feedforward off");
  }
  {  // Dropout beyond the limit, reaction stop: the reference decelerates from its velocity.
    ScriptCard card(1, 1);
    ControllerOptions o = channel_options(1, 1, 1, 1);
    o.dropout_limit = 2;
    o.dropout_reaction = Reaction::kStop;
    o.stop_decel[0] = 10.0;
    Controller c;
    Error err;
    c.configure(o, t, card, err);
    card.y_[0] = 0.0;
    for (int k = 0; k < 20; ++k) c.tick();
    card.fresh = false;
    c.tick();
    c.tick();
    check(!c.faulted() && c.status().stale_run == 2, "two stale samples tolerated with dropout_limit = 2");
    c.tick();
    check(c.status().fault == Status::kFaultDropout && c.status().fault_tick == 22, "third stale sample faults");
    // Stop profile: from r(21) with velocity v; each tick speed -= decel T, position += speed T.
    double pos = r[21], speed = v;
    speed -= 10.0 * T;
    pos += speed * T;
    check_close(c.reference()[0], pos, 1e-15, "stop: first profile step");
    card.fresh = true;
    for (int i = 0; i < 10; ++i) {
      c.tick();
      speed = std::fmax(0.0, speed - 10.0 * T);
      pos += speed * T;
      check_close(c.reference()[0], pos, 1e-14, "stop: profile decelerates at stop_decel");
      check_close(card.out[0], -Kp * (0.0 - pos), 1e-13, "stop: feedback only towards the profile");
    }
    check(speed == 0.0, "stop profile reached rest within 10 ticks");
    // At rest: distance travelled v^2 / (2 a) up to the discretisation, here exactly the sum.
    double d = 0.0;
    for (double s2 = v - 10.0 * T; s2 > 0.0; s2 -= 10.0 * T) d += s2 * T;
    check_close(c.reference()[0], r[21] + d, 1e-14, "stop: at rest after the braking distance");
  }
  {  // End of tables with at_end = stop.
    ScriptCard card(1, 1);
    ControllerOptions o = channel_options(1, 1, 1, 1);
    o.at_end = AtEnd::kStop;
    o.stop_decel[0] = 100.0;
    Controller c;
    Error err;
    c.configure(o, t, card, err);
    for (std::int64_t k = 0; k < N; ++k) c.tick();
    check(!c.faulted(), "no fault inside the table");
    c.tick();
    check(c.status().fault == Status::kFaultEndOfTable && c.status().fault_tick == N &&
              c.status().reaction == Reaction::kStop,
          "end of tables: fault at tick N, controlled stop");
    // v = 0.5, a = 100: speed 0.5 - 1.0 < 0 -> rest at once at r(N-1).
    check_close(c.reference()[0], r[static_cast<std::size_t>(N - 1)], 1e-15, "end stop: at rest at the last reference");
  }
}

void test_safe_states_hold_where_the_axis_is() {
  // Issue 11 A: the safe state's target is the axis' position, never a value not measured.
  const double T = 0.01, Kp = 5.0;
  const std::int64_t N = 60;
  std::vector<double> r = ramp(N, 1, 0.5, T);
  TableFile f;
  check(load(f, "controller_safe_states.lqt"), "safe-state table loads");
  const Table& t = f.table();
  check(holds_reference(t, r), "safe-state table: the reference r");
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (Reaction reaction : {Reaction::kHold, Reaction::kStop}) {
    // NaN at tick 0, the joint at 0.3 and the reference at 0: nothing valid to hold yet.
    ScriptCard card(1, 1);
    ControllerOptions o = channel_options(1, 1, 1, 1);
    o.sensor_reaction = reaction;
    o.stop_decel[0] = 1.0;
    Controller c;
    Error err;
    check(c.configure(o, t, card, err) == Status::kOk, "tick-0 configure");
    card.y_[0] = nan;
    c.tick();
    check(c.status().fault == Status::kFaultSensor && c.status().fault_tick == 0 && card.out[0] == 0.0,
          "tick 0: sensor fault, output 0");
    card.y_[0] = 0.3;
    c.tick();
    check_close(card.out[0], 0.0, 0.0, "tick 0 fault: the first valid sample becomes the target, no drive to r");
    check_close(c.reference()[0], 0.3, 0.0, "tick 0 fault: the target is where the axis is");
    card.y_[0] = 0.31;
    for (int i = 0; i < 5; ++i) c.tick();
    check_close(card.out[0], -Kp * (0.31 - 0.3), 1e-15, "tick 0 fault: regulation to the axis' position, at rest");
    check_close(c.reference()[0], 0.3, 0.0, "tick 0 fault: the target does not move (stop has nothing to brake)");
    check(c.status().zeroed_outputs == 1, "one tick with nothing to regulate against");
  }
  {  // Dropout with dropout_limit 2: the last fresh sample is 3 ticks old at the fault.
    ScriptCard card(1, 1);
    ControllerOptions o = channel_options(1, 1, 1, 1);
    o.dropout_limit = 2;
    o.dropout_reaction = Reaction::kHold;
    Controller c;
    Error err;
    c.configure(o, t, card, err);
    card.y_[0] = 0.1;
    for (int k = 0; k < 10; ++k) c.tick();
    card.fresh = false;
    for (int k = 0; k < 4; ++k) c.tick();  // ticks 10..13 stale: the fault at 12
    check(c.status().fault == Status::kFaultDropout && c.status().fault_tick == 12 && card.out[0] == 0.0,
          "dropout: stale samples in the safe state write 0");
    card.fresh = true;
    card.y_[0] = 0.12;  // the joint moved while the card was stale
    c.tick();
    check_close(c.reference()[0], 0.12, 0.0, "dropout: hold takes the first fresh sample, not the stale one");
    check_close(card.out[0], 0.0, 0.0, "dropout: no drive back to the old position");
  }
  {  // Stop after a dropout regulates only on fresh samples.
    ScriptCard card(1, 1);
    ControllerOptions o = channel_options(1, 1, 1, 1);
    o.dropout_reaction = Reaction::kStop;
    o.stop_decel[0] = 100.0;
    Controller c;
    Error err;
    c.configure(o, t, card, err);
    for (int k = 0; k < 10; ++k) c.tick();
    card.fresh = false;
    c.tick();
    c.tick();
    check(c.status().fault_tick == 10 && card.out[0] == 0.0, "stop: stale samples write 0");
    card.fresh = true;
    c.tick();
    check_close(card.out[0], -Kp * (0.0 - r[9]), 1e-14, "stop: fresh again, feedback to the profile's rest at r(9)");
  }
  {  // delay: nothing computed before the fault is written at or after it.
    ScriptCard card(1, 1);
    ControllerOptions o = channel_options(1, 1, 1, 1);
    o.delay = true;
    o.sensor_limit[0] = 1.0;
    o.sensor_reaction = Reaction::kHold;
    Controller c;
    Error err;
    c.configure(o, t, card, err);
    card.y_[0] = -0.2;  // u = Kp (r + 0.2) != 0 every normal tick
    for (int k = 0; k < 10; ++k) c.tick();
    check_close(card.out[0], Kp * (r[8] + 0.2), 1e-14, "delay: the card gets the previous tick's output");
    card.y_[0] = 5.0;
    c.tick();
    check(c.status().fault_tick == 10 && card.out[0] == 0.0, "delay: the fault tick writes 0, not the pending output");
    card.y_[0] = -0.19;
    c.tick();
    check_close(card.out[0], 0.0, 0.0, "delay: then the safe output of the fault tick (0: its sample was bad)");
    c.tick();
    check_close(card.out[0], -Kp * (-0.19 + 0.2), 1e-14, "delay: then hold's output, one tick late");
  }
  {  // delay with a fault latched after the law (saturation): that tick's output is never written.
    ScriptCard card(1, 1);
    ControllerOptions o = channel_options(1, 1, 1, 1);
    o.delay = true;
    o.u_max[0] = 0.1;
    o.saturation_check = true;
    o.saturation_time = 0.025;  // the third limited tick faults
    o.saturation_reaction = Reaction::kHold;
    Controller c;
    Error err;
    c.configure(o, t, card, err);
    card.y_[0] = -1.0;
    c.tick();
    c.tick();
    check_close(card.out[0], 0.1, 0.0, "delay: limited output one tick late");
    c.tick();
    check(c.status().fault == Status::kFaultSaturation && c.status().fault_tick == 2 && card.out[0] == 0.0,
          "delay: the saturation tick writes 0");
    c.tick();
    check_close(card.out[0], 0.0, 0.0, "delay: the saturated output of the fault tick is dropped");
    c.tick();
    check_close(card.out[0], 0.0, 0.0, "delay: hold at the fault tick's sample, at rest there");
  }
}

void test_watchdog_saturation_nonfinite() {
  const double T = 0.01;
  const std::int64_t N = 50;
  // Kp = 5, Kv = 0, r = ramp(N, 1, 1.0, T); x_opt = u_opt = 0 and y_opt:
  std::vector<double> y_opt(static_cast<std::size_t>(N));
  for (std::int64_t k = 0; k < N; ++k) y_opt[static_cast<std::size_t>(k)] = 0.5 * static_cast<double>(k) * T;
  TableFile f;
  check(load(f, "controller_watchdog.lqt"), "watchdog table loads");
  const Table& t = f.table();
  check(holds_reference(t, ramp(N, 1, 1.0, T)) && t.has_trajectory() && t.y_opt(N - 1)[0] == y_opt.back(),
        "watchdog table: the reference r and y_opt");
  {
    ScriptCard card(1, 1);
    ControllerOptions o = channel_options(1, 1, 1, 1);
    o.watchdog = true;
    o.watchdog_limit[0] = 0.05;
    o.watchdog_reaction = Reaction::kHold;
    Controller c;
    Error err;
    check(c.configure(o, t, card, err) == Status::kOk, "watchdog configure");
    // The measured output drifts from y_opt by 0.004 k: |e| > 0.05 first at k = 13.
    for (int k = 0; k < 20 && !c.faulted(); ++k) {
      card.y_[0] = y_opt[static_cast<std::size_t>(k)] + 0.004 * k;
      c.tick();
    }
    check(c.status().fault == Status::kFaultWatchdog && c.status().fault_tick == 13 &&
              c.status().reaction == Reaction::kHold,
          "watchdog: first tick with |y - y_opt| > limit");
    check_close(c.status().fault_value, 0.004 * 13, 1e-12, "watchdog: logged error");
  }
  {
    ScriptCard card(1, 1);
    ControllerOptions o = channel_options(1, 1, 1, 1);
    o.u_max[0] = 0.1;
    o.saturation_check = true;
    o.saturation_time = 0.055;  // 6 ticks at 10 ms: 0.06 s > 0.055 s
    o.saturation_reaction = Reaction::kZero;
    Controller c;
    Error err;
    c.configure(o, t, card, err);
    card.y_[0] = -1.0;  // u = 5 (r + 1) > 0.1 every tick
    for (int k = 0; k < 10 && !c.faulted(); ++k) c.tick();
    check(c.status().fault == Status::kFaultSaturation && c.status().fault_tick == 5,
          "saturation: fault once limited for more than saturation_time");
    check_close(card.out[0], 0.1, 0.0, "saturation tick itself is limited");
    c.tick();
    check(card.out[0] == 0.0, "saturation reaction zero from the next tick");
  }
  {
    TableFile fb;  // Kp = 1e308, r = 0, N = 10
    check(load(fb, "controller_huge_gain.lqt"), "huge-gain table loads");
    const Table& tb = fb.table();
    ScriptCard card(1, 1);
    ControllerOptions o = channel_options(1, 1, 1, 1);
    Controller c;
    Error err;
    c.configure(o, tb, card, err);
    card.y_[0] = 10.0;  // -1e308 * 10 = -inf
    c.tick();
    check(c.status().fault == Status::kFaultNonFiniteOutput && card.out[0] == 0.0 && card.writes == 1,
          "non-finite output: never written, zeros instead");
  }
}

void test_computed_torque() {
  // The torque the controller computes, applied to the arm it models, must give the commanded
  // task acceleration: p'' = J q'' + J' q' with q'' = M^-1 (n + tau)  (1).
  // The fixture: N = 3, G = [-100 -14.1] per axis, F = Kv = 0, u_ff(0) = (0.3, -0.2), and the
  // arm model a below.
  ArmParams a;
  a.l1 = 0.9, a.l2 = 0.7, a.m1 = 2.0, a.m2 = 1.5, a.lc1 = 0.4, a.lc2 = 0.3, a.I1 = 0.1, a.I2 = 0.05, a.g = 9.81;
  TableFile f;
  check(load(f, "controller_computed_torque.lqt"), "computed-torque table loads");
  const Table& t = f.table();
  const double model[9] = {a.l1, a.l2, a.m1, a.m2, a.lc1, a.lc2, a.I1, a.I2, a.g};
  bool same_model = t.loaded() && t.model_size() == 9;
  for (int i = 0; same_model && i < 9; ++i) same_model = t.model()[i] == model[i];
  check(same_model && t.G(0)[1] == -14.1 && t.u_ff(0)[0] == 0.3 && t.u_ff(0)[1] == -0.2,
        "computed-torque table: the arm model, G and u_ff");
  ScriptCard card(4, 2);
  ControllerOptions o;
  o.source = FeedbackSource::kArmKinematics;
  o.input_channels = 4, o.output_channels = 2, o.map_rows = 1, o.map_cols = 2;
  o.output_map[0][0] = 1.0;
  Controller c;
  Error err;
  check(c.configure(o, t, card, err) == Status::kOk, "computed-torque configure");
  const Vec2 q(0.4, 1.1), qd(0.3, -0.5);
  card.y_[0] = q(0), card.y_[1] = q(1), card.y_[2] = qd(0), card.y_[3] = qd(1);
  c.tick();
  // Task state by hand: p = (l1 c1 + l2 c12, l1 s1 + l2 s12), p' = J q'.
  const double c1 = std::cos(q(0)), s1 = std::sin(q(0)), c12 = std::cos(q(0) + q(1)), s12 = std::sin(q(0) + q(1));
  const double px = a.l1 * c1 + a.l2 * c12, py = a.l1 * s1 + a.l2 * s12;
  const double vx = (-a.l1 * s1 - a.l2 * s12) * qd(0) - a.l2 * s12 * qd(1);
  const double vy = (a.l1 * c1 + a.l2 * c12) * qd(0) + a.l2 * c12 * qd(1);
  const double ux = -100.0 * px - 14.1 * vx + 0.3, uy = -100.0 * py - 14.1 * vy - 0.2;
  check_close(c.control()[0], ux, 1e-12, "CT: task command u_x = G [p, p'] + u_ff");
  check_close(c.control()[1], uy, 1e-12, "CT: task command u_y");
  const Vec2 tau(card.out[0], card.out[1]);
  const Vec2 qdd = arm_inertia(a, q).ldlt().solve(arm_bias(a, q, qd) + tau);
  const Vec2 pdd = arm_jacobian(a, q) * qdd + arm_jdot_qdot(a, q, qd);
  check_close(pdd(0), ux, 1e-9, "CT: resulting task acceleration x equals u");
  check_close(pdd(1), uy, 1e-9, "CT: resulting task acceleration y equals u");
}

// ---------------------------------------------------------------------------------------------

void test_log_format() {
  // format_g17 is printf("%.17g") exactly.
  std::uint64_t state = 0x9E3779B97F4A7C15ULL;
  char a[64], b[64];
  const double specials[] = {0.0, -0.0, 1.0, 0.1, 1e-300, 5e-324, 1.7976931348623157e308, 123456789012345678.0,
                             std::numeric_limits<double>::infinity(), -std::numeric_limits<double>::infinity(),
                             std::numeric_limits<double>::quiet_NaN()};
  for (double v : specials) {
    format_g17(a, v);
    std::snprintf(b, sizeof b, "%.17g", v);
    check(std::strcmp(a, b) == 0, "format_g17 == %.17g on special values");
  }
  for (int i = 0; i < 20000; ++i) {
    state ^= state << 13, state ^= state >> 7, state ^= state << 17;
    double v;
    std::memcpy(&v, &state, 8);
    if (!std::isfinite(v)) continue;
    format_g17(a, v);
    std::snprintf(b, sizeof b, "%.17g", v);
    if (std::strcmp(a, b) != 0) {
      check(false, "format_g17 == %.17g on random doubles");
      break;
    }
    check(std::strtod(a, nullptr) == v, "%.17g round-trips");
  }

  const std::string dir = temp_dir();
  const std::string path = dir + "/log.csv";
  LogLayout L;
  L.init(2, 1, 1, false);
  check(L.columns() == 14 && L.name(4) == "r0" && L.name(13) == "uff1", "log layout names");
  {
    CsvLog log;
    Error err;
    check(log.open(path.c_str(), L, err) == Status::kOk, "log opens");
    double row[14] = {3, 0.03, 0, 0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0};
    log.append(row);
    check(access(path.c_str(), F_OK) != 0, "log not under its final name before commit");
    check(log.commit(err) == Status::kOk, "log commits");
  }
  std::FILE* f = std::fopen(path.c_str(), "r");
  char line[512] = {0};
  check(f && std::fgets(line, sizeof line, f) &&
            std::strcmp(line, "tick,t,fault_code,reaction,r0,y0,ytrue0,u0,uff0,r1,y1,ytrue1,u1,uff1\n") == 0,
        "log header");
  check(f && std::fgets(line, sizeof line, f) &&
            std::strncmp(line, "3,0.029999999999999999,0,0,0.10000000000000001,", 47) == 0,
        "log row: integers plain, numbers %.17g");
  if (f) std::fclose(f);
  {
    CsvLog log;
    Error err;
    const std::string p2 = dir + "/abandoned.csv";
    log.open(p2.c_str(), L, err);
    log.abandon();
    check(access(p2.c_str(), F_OK) != 0, "abandoned log leaves no file");
  }
  {
    CsvLog log;
    Error err;
    check(log.open("/nonexistent-dir/log.csv", L, err) == Status::kConfigIo, "log in a missing directory");
    check_msg(err, "/nonexistent-dir/log.csv: cannot create the log", "log open error names the path");
  }
  std::string cmd = "rm -rf " + dir;
  check(std::system(cmd.c_str()) == 0, "cleanup");
}

void test_hil_p_loop_ramp_error() {
  // (45): a P loop on the single integrator z' = K v tracking a ramp of slope rdot settles to
  // e = rdot / (K Kp). Sampled with ZOH the discrete loop has the same steady ramp error.
  const double T = 0.01, Kp = 10.0, K = 2.0, slope = 0.5;
  const std::int64_t N = 400;
  std::vector<double> r(static_cast<std::size_t>(N));
  for (std::int64_t k = 0; k < N; ++k) r[static_cast<std::size_t>(k)] = slope * static_cast<double>(k) * T;
  const std::string tpath = fixture("controller_hil_ramp.lqt");  // Kp, Kv = 0, the ramp r
  {
    TableFile f;
    check(load(f, "controller_hil_ramp.lqt") && holds_reference(f.table(), r), "HIL table: the ramp r");
  }
  const char* text = "[plant]\nkind = \"single_integrator\"\nK = 2.0\n[controller]\nrate_hz = 100\n";
  auto cfg = std::make_unique<RunConfig>();
  Error err;
  check(load_config_text(text, std::strlen(text), "p.toml", *cfg, err) == Status::kOk, "HIL config");
  auto hil = std::make_unique<HilRun>();
  check(hil->setup(*cfg, tpath.c_str(), err) == Status::kOk, "HIL setup");
  if (err.status != Status::kOk) std::fprintf(stderr, "  %s\n", err.message);
  MemoryLog mem(hil->layout(), N);
  HilOptions o;
  HilResult res;
  check(hil->run(o, &mem, res, err) == Status::kOk && res.ticks == N, "HIL run");
  const double e = mem.column(4)[N - 1] - mem.column(6)[N - 1];  // r0 - ytrue0
  check_close(e, slope / (K * Kp), 1e-9, "P loop ramp error (45) = rdot / (K Kp)");
  check(mem.column(5)[N - 1] == mem.column(6)[N - 1], "noise-free card: measured = true output");

  // A table that does not fit the configuration is refused before the run.
  const char* two = "[plant]\nkind = \"single_integrator\"\naxes = 2\n[controller]\nrate_hz = 100\n";
  auto cfg2 = std::make_unique<RunConfig>();
  load_config_text(two, std::strlen(two), "two.toml", *cfg2, err);
  auto hil2 = std::make_unique<HilRun>();
  check(hil2->setup(*cfg2, tpath.c_str(), err) == Status::kTableExpectMismatch, "axes mismatch refused");
  const char* fast = "[plant]\nkind = \"single_integrator\"\n[controller]\nrate_hz = 1000\n";
  auto cfg3 = std::make_unique<RunConfig>();
  load_config_text(fast, std::strlen(fast), "fast.toml", *cfg3, err);
  auto hil3 = std::make_unique<HilRun>();
  check(hil3->setup(*cfg3, tpath.c_str(), err) == Status::kTablePeriodMismatch, "period mismatch refused");
}

}  // namespace

int main() {
  test_toml();
  test_config();
  test_p_law_and_velocity_term();
  test_delay_limits_repeat();
  test_state_feedback_with_uff_and_per_sample_gains();
  test_faults_zero_hold_stop();
  test_safe_states_hold_where_the_axis_is();
  test_watchdog_saturation_nonfinite();
  test_computed_torque();
  test_log_format();
  test_hil_p_loop_ramp_error();
  return lqtrack::test::finish("test_controller");
}

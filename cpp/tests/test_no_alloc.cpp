// Proof that the control tick never touches the heap. Every allocation is counted: operator
// new / delete are replaced by counting versions, and below them malloc itself is counted (under
// AddressSanitizer through its malloc/free hooks, otherwise by interposing malloc, calloc,
// realloc and free on glibc's), so Eigen's aligned_malloc and stdio buffers are caught too.
// Across thousands of HIL ticks of every law (P feedback, state feedback with per-sample gains,
// computed torque, preview with the table's or a streamed reference, compact tables with a gain
// segment, the constrained law), with faults firing and both log sinks taking rows, the count
// must not move.
// Setup (configure, load, opening the log) may allocate. The tables are written at test time by
// the Python writer (lqtrack.tables.write_tables) into $LQTRACK_TABLE_FIXTURES; their values are
// given in tests/test_cpp_unit.py (N = 3000 samples at T = 0.01).
#include <unistd.h>

#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <new>
#include <string>
#include <utility>
#include <vector>

#include "lqtrack/config.hpp"
#include "lqtrack/hil.hpp"
#include "lqtrack/run_log.hpp"
#include "lqtrack/urdf_law.hpp"
#include "lqtrack/urdf_model.hpp"
#include "lqtrack/urdf_plant.hpp"
#include "check.hpp"

#if defined(__SANITIZE_ADDRESS__)
// Declared here: gcc's libasan exports it, but gcc ships no <sanitizer/allocator_interface.h>.
extern "C" int __sanitizer_install_malloc_and_free_hooks(void (*malloc_hook)(const volatile void*, std::size_t),
                                                          void (*free_hook)(const volatile void*));
#define LQTRACK_ASAN 1
#endif

namespace {
std::atomic<long> g_allocs{0};
}  // namespace

#if defined(LQTRACK_ASAN)
namespace {
void on_malloc(const volatile void*, std::size_t) { ++g_allocs; }
void on_free(const volatile void* p) {
  if (p) ++g_allocs;
}
const int g_hooks = __sanitizer_install_malloc_and_free_hooks(on_malloc, on_free);
}  // namespace
#else
extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void __libc_free(void*);
void* malloc(std::size_t n) {
  ++g_allocs;
  return __libc_malloc(n);
}
void* calloc(std::size_t n, std::size_t s) {
  ++g_allocs;
  return __libc_calloc(n, s);
}
void* realloc(void* p, std::size_t n) {
  ++g_allocs;
  return __libc_realloc(p, n);
}
void free(void* p) {
  if (p) ++g_allocs;
  __libc_free(p);
}
}
#endif

void* operator new(std::size_t n) {
  ++g_allocs;
  if (void* p = std::malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t n) {
  ++g_allocs;
  if (void* p = std::malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void* operator new(std::size_t n, const std::nothrow_t&) noexcept {
  ++g_allocs;
  return std::malloc(n ? n : 1);
}
void* operator new[](std::size_t n, const std::nothrow_t&) noexcept {
  ++g_allocs;
  return std::malloc(n ? n : 1);
}
void operator delete(void* p) noexcept {
  if (p) ++g_allocs;
  std::free(p);
}
void operator delete[](void* p) noexcept {
  if (p) ++g_allocs;
  std::free(p);
}
void operator delete(void* p, std::size_t) noexcept {
  if (p) ++g_allocs;
  std::free(p);
}
void operator delete[](void* p, std::size_t) noexcept {
  if (p) ++g_allocs;
  std::free(p);
}

namespace {

using lqtrack::test::check;

struct Case {
  const char* name;
  const char* table;  // the fixture file
  std::string toml;
  std::int64_t fault_tick = -1;  // where the injected fault must latch (-1: not checked)
  std::int64_t ticks = 0;        // the run's length where not the common one (0)
};

std::string fixture(const char* name) {
  const char* dir = std::getenv("LQTRACK_TABLE_FIXTURES");
  return std::string(dir ? dir : ".") + "/" + name;
}

// reference: preview tables only, a streamed reference file ("" = the table's r).
void run_case(const Case& c, const std::string& dir, std::int64_t ticks, const std::string& reference = "") {
  char what[sizeof(lqtrack::Error::message) + 200];
  const std::string tpath = fixture(c.table);
  std::snprintf(what, sizeof what, "%s: the table %s is there", c.name, c.table);
  if (!check(access(tpath.c_str(), R_OK) == 0, what)) return;
  auto cfg = std::make_unique<lqtrack::RunConfig>();
  lqtrack::Error err;
  auto hil = std::make_unique<lqtrack::HilRun>();
  if (!reference.empty()) hil->set_reference(reference.c_str());
  const bool set_up = lqtrack::load_config_text(c.toml.data(), c.toml.size(), c.name, *cfg, err) == lqtrack::Status::kOk &&
                      hil->setup(*cfg, tpath.c_str(), err) == lqtrack::Status::kOk;
  std::snprintf(what, sizeof what, "%s: setup: %s", c.name, err.message);
  if (!check(set_up, what)) return;
  lqtrack::MemoryLog memory(hil->layout(), ticks);
  lqtrack::CsvLog csv;
  const std::string lpath = dir + "/" + c.name + ".csv";
  const bool opened = csv.open(lpath.c_str(), hil->layout(), err) == lqtrack::Status::kOk;
  std::snprintf(what, sizeof what, "%s: log: %s", c.name, err.message);
  if (!check(opened, what)) return;
  lqtrack::TeeLog tee(&memory, &csv);
  lqtrack::HilOptions o;
  o.ticks = ticks;
  lqtrack::HilResult res;
  const long before = g_allocs.load();
  const lqtrack::Status st = hil->run(o, &tee, res, err);
  const long after = g_allocs.load();
  std::snprintf(what, sizeof what, "%s: run: %s (%lld ticks)", c.name, err.message, static_cast<long long>(res.ticks));
  check(st == lqtrack::Status::kOk && res.ticks >= 1000, what);
  std::snprintf(what, sizeof what, "%s: %ld heap allocations or frees in %lld ticks", c.name, after - before,
                static_cast<long long>(res.ticks));
  if (check(after == before, what)) {
    std::printf("%-28s %7lld ticks, fault %3d, 0 allocations\n", c.name, static_cast<long long>(res.ticks),
                static_cast<int>(res.status.fault));
  }
  if (c.fault_tick >= 0) {
    std::snprintf(what, sizeof what, "%s: the fault at tick %lld (got %lld)", c.name,
                  static_cast<long long>(c.fault_tick), static_cast<long long>(res.status.fault_tick));
    check(res.status.fault_tick == c.fault_tick, what);
  }
  csv.commit(err);
  // And stepping tick by tick (the bindings' path).
  const long b2 = g_allocs.load();
  for (int i = 0; i < 1000; ++i) hil->step();
  std::snprintf(what, sizeof what, "%s: allocation in step()", c.name);
  check(g_allocs.load() == b2, what);
}

// The URDF arm model's per-tick evaluation (pose, M, b, J, J'q', friction, and the solves a
// computed-torque tick makes with them) on a 7-joint chain of mixed axes, one prismatic, and the
// emulated URDF arm stepping under those torques.
lqtrack::UrdfModel urdf_chain() {
  lqtrack::UrdfModel m;
  m.nv = 7;
  m.frame_parent = 6;
  m.frame_p = lqtrack::Vec3(0.0, 0.0, 0.1);
  for (int i = 0; i < m.nv; ++i) {
    lqtrack::UrdfJoint& j = m.joints[i];
    j.parent = i - 1;
    j.prismatic = i == 3;
    j.axis = i % 3 == 0 ? lqtrack::Vec3::UnitZ() : (i % 3 == 1 ? lqtrack::Vec3::UnitY() : lqtrack::Vec3::UnitX());
    j.p = lqtrack::Vec3(0.0, 0.05 * i, 0.3);
    j.mass = 1.0 + i;
    j.com = lqtrack::Vec3(0.0, 0.0, 0.15);
    j.inertia = lqtrack::Mat3::Identity() * 0.01;
    j.damping = 0.1;
    j.friction = 0.2;
    j.effort = 50.0;
  }
  return m;
}

// PLANT.toml of kind "urdf" for the chain (the arm of tests/test_cpp_unit.py's law-10 tables).
std::string urdf_plant_toml(int axes) {
  double v[lqtrack::urdf_model_values(lqtrack::kMaxUrdfJoints)];
  const lqtrack::UrdfModel m = urdf_chain();
  lqtrack::urdf_model_write(m, v);
  std::string s = "[plant]\nkind = \"urdf\"\naxes = " + std::to_string(axes) + "\nmodel = [";
  char num[40];
  for (std::int64_t i = 0; i < lqtrack::urdf_model_values(m.nv); ++i) {
    std::snprintf(num, sizeof num, "%s%.17g", i ? ", " : "", v[i]);
    s += num;
  }
  return s + "]\ntau_max = 50\n[controller]\nrate_hz = 100\nat_end = \"hold\"\n";
}

void urdf_model_case() {
  constexpr int kEvaluations = 2000;  // every branch each time; more only costs sanitizer time
  const lqtrack::UrdfModel m = urdf_chain();
  lqtrack::UrdfPlantParams pp;
  pp.model = m;
  lqtrack::UrdfPlant plant;
  lqtrack::Error err;
  lqtrack::UrdfLaw task, joint;
  task.task = true;
  task.axes = 3;
  task.null_kp = 4.0;
  task.null_kd = 4.0;
  joint.axes = 7;
  check(lqtrack::urdf_law_check(m, task, err) == lqtrack::Status::kOk &&
            lqtrack::urdf_law_check(m, joint, err) == lqtrack::Status::kOk,
        "urdf model: the laws check");
  check(plant.configure(pp, err) == lqtrack::Status::kOk, "urdf model: the emulated arm configures");
  double q[7], qd[7];
  lqtrack::UrdfPose pose;
  lqtrack::UrdfMat M;
  lqtrack::UrdfVec b, f;
  lqtrack::UrdfJac J;
  double sum = 0.0;
  const long before = g_allocs.load();
  for (int k = 0; k < kEvaluations; ++k) {
    for (int i = 0; i < 7; ++i) q[i] = 0.3 * std::sin(0.001 * k * (i + 1)), qd[i] = std::cos(0.002 * k * (i + 1));
    lqtrack::urdf_pose(m, q, pose);
    lqtrack::urdf_inertia(m, pose, M);
    lqtrack::urdf_bias(m, pose, qd, b);
    lqtrack::urdf_jacobian(m, pose, J);
    lqtrack::urdf_friction(m, qd, 0.01, f);
    const lqtrack::Vec3 jd = lqtrack::urdf_jdot_qdot(m, pose, qd);
    sum += M(0, 0) + b(0) + J(0, 0) + f(0) + jd(0);
    // the law itself: task space (3 axes, null-space term) and joint space
    const double u[7] = {1.0, -0.5, 0.2, 0.1, 0.0, -0.1, 0.3};
    double tau[7], tau_joint[7];
    lqtrack::urdf_law_torque(m, task, pose, q, qd, u, tau);
    lqtrack::urdf_law_torque(m, joint, pose, q, qd, u, tau_joint);
    for (int i = 0; i < 7; ++i) sum += tau[i] + tau_joint[i];
    if (k % 20 == 0) plant.step(tau);  // RK4, 10 substeps of M^-1 (tau - b - f)
  }
  sum += plant.energy();
  const long after = g_allocs.load();
  char what[160];
  std::snprintf(what, sizeof what, "urdf model: %ld heap allocations or frees in %d evaluations", after - before,
                kEvaluations);
  if (check(after == before && std::isfinite(sum), what)) {
    std::printf("%-28s %7d evaluations, 0 allocations\n", "urdf_model_7_joints", kEvaluations);
  }
}

}  // namespace

int main() {
#if defined(LQTRACK_ASAN)
  if (g_hooks == 0) {
    std::fprintf(stderr, "FAIL: could not install the sanitizer malloc hooks\n");
    return 1;
  }
#endif
  {  // The counter sees a plain malloc and an Eigen dynamic matrix.
    const long b = g_allocs.load();
    void* volatile p = std::malloc(64);
    std::free(p);
    Eigen::MatrixXd m = Eigen::MatrixXd::Zero(5, 5);
    if (g_allocs.load() - b < 3 || m(0, 0) != 0.0) {
      std::fprintf(stderr, "FAIL: the allocation counter does not count (%ld)\n", g_allocs.load() - b);
      return 1;
    }
  }
  char tmpl[] = "/tmp/lqtrack-noalloc-XXXXXX";
  const char* d = mkdtemp(tmpl);
  if (!d) return 1;
  const std::string dir = d;
  const std::int64_t ticks = 5000;  // past the tables' end (N = 3000): at_end paths too
  std::vector<Case> cases;
  std::vector<std::pair<Case, std::string>> streamed;  // and the reference stream file

  // P feedback on 6 hydraulic joints with a noisy, quantising card and velocity feedforward
  // (Kp = 8, Kv = 1, r = 0.3 sin(0.7 (j + 1) t)).
  {
    const char* s = "no_alloc_p_6_joints.lqt";
    cases.push_back({"p_feedback_6_joints", s,
                     "[plant]\nkind = \"hydraulic\"\naxes = 6\n[card]\nnoise_std = 1e-4\nadc_quantum = 1e-5\n"
                     "dac_min = -10\ndac_max = 10\ndac_bits = 12\n[controller]\nrate_hz = 100\ndelay = true\n"
                     "at_end = \"repeat\"\nu_max = 2.0\n"});
  }
  // State feedback (lq_discrete) with per-sample gains on 3 hydraulic joints measuring the state
  // (G_k = [-8 -0.05 -1e-4], F = 8, u_ff = 0.01, the wave as r and y_opt).
  {
    const char* s = "no_alloc_lq_discrete.lqt";
    cases.push_back({"lq_discrete_state_feedback", s,
                     "[plant]\nkind = \"hydraulic\"\naxes = 3\nsense = \"state\"\n[controller]\nrate_hz = 100\n"
                     "at_end = \"hold\"\n[faults]\nwatchdog_limit = 10.0\n"});
    // Without the watchdog: the lanes tick of 3-state axes (the P cases take the 1-state one).
    cases.push_back({"lq_discrete_lanes_tick", s,
                     "[plant]\nkind = \"hydraulic\"\naxes = 3\nsense = \"state\"\n[controller]\nrate_hz = 100\n"
                     "at_end = \"hold\"\n"});
  }
  // Computed torque on the 2-link arm (1 kHz RK4 plant), payload mismatch, stopping at the end
  // (G = [-100 -14.1], F = 100, Kv = 14.1, a circle of radius 0.2 about (1.2, 0.6)).
  {
    const char* s = "no_alloc_computed_torque.lqt";
    cases.push_back({"computed_torque_arm", s,
                     "[plant]\nkind = \"two_link_arm\"\npayload = 0.2\nq0 = [0.2, 1.2]\n[controller]\nrate_hz = 100\n"
                     "at_end = \"stop\"\n[faults]\npost_fault_time = 100.0\n"});
  }
  // Faults firing mid-run: sensor NaN with hold, then the run continues in the safe state.
  {
    const char* s = "no_alloc_p_2_joints.lqt";  // Kp = 8, Kv = 0, the wave
    cases.push_back({"sensor_fault_hold", s,
                     "[plant]\nkind = \"hydraulic\"\naxes = 2\n[[card.fault]]\nkind = \"nan\"\ntick = 700\nticks = 20\n"
                     "[controller]\nrate_hz = 100\n[faults]\nreaction = \"hold\"\npost_fault_time = 100.0\n"});
    cases.push_back({"dropout_fault_stop", s,
                     "[plant]\nkind = \"hydraulic\"\naxes = 2\n[[card.fault]]\nkind = \"stale\"\ntick = 900\nticks = 5\n"
                     "[controller]\nrate_hz = 100\n[faults]\nreaction = \"stop\"\npost_fault_time = 100.0\n"});
    cases.push_back({"saturation_fault_zero", s,
                     "[plant]\nkind = \"hydraulic\"\naxes = 2\n[controller]\nrate_hz = 100\nu_max = 0.05\n"
                     "[faults]\nsaturation_time = 0.5\nreaction = \"zero\"\npost_fault_time = 100.0\n"});
  }
  // The machine unlike the model: dead time, Coulomb friction, a second resonance, valve asymmetry.
  cases.push_back({"hydraulic_mismatch", "no_alloc_p_2_joints.lqt",
                   "[plant]\nkind = \"hydraulic\"\naxes = 2\nmodel_mismatch = true\ndead_time = [1, 2]\n"
                   "friction = 0.05\nomega_2 = 150\nzeta_2 = 0.1\nasymmetry = 0.1\n[controller]\nrate_hz = 100\n"});
  // The safe states' own paths: a target still to be taken (tick 0, after a dropout, after a
  // stale run), stale samples in the safe state, and the delayed output dropped at the fault.
  {
    const char* s = "no_alloc_p_2_joints.lqt";  // Kp = 8, Kv = 0, the wave
    const std::string plant = "[plant]\nkind = \"hydraulic\"\naxes = 2\nx0 = [0.3, 0.0, 0.0]\n";
    for (const char* reaction : {"hold", "stop"}) {
      const std::string faults = std::string("[faults]\nreaction = \"") + reaction + "\"\npost_fault_time = 100.0\n";
      const bool hold = reaction[0] == 'h';
      cases.push_back({hold ? "hold_nan_at_tick_0_delay" : "stop_nan_at_tick_0_delay", s,
                       plant + "[[card.fault]]\nkind = \"nan\"\ntick = 0\nticks = 3\n"
                       "[controller]\nrate_hz = 100\ndelay = true\n" + faults, 0});
      cases.push_back({hold ? "hold_after_dropout_delay" : "stop_after_dropout_delay", s,
                       plant + "[[card.fault]]\nkind = \"stale\"\ntick = 800\nticks = 6\n"
                       "[controller]\nrate_hz = 100\ndelay = true\n" + faults + "dropout_limit = 2\n", 802});
      cases.push_back({hold ? "hold_after_stale_run" : "stop_after_stale_run", s,
                       plant + "[[card.fault]]\nkind = \"stale\"\ntick = 800\nticks = 3\n"
                       "[[card.fault]]\nkind = \"inf\"\ntick = 803\n"
                       "[controller]\nrate_hz = 100\n" + faults + "dropout_limit = 3\n", 803});
    }
    cases.push_back({"saturation_hold_delay", s,
                     plant + "[controller]\nrate_hz = 100\ndelay = true\nu_max = 0.05\n"
                     "[faults]\nsaturation_time = 0.5\nreaction = \"hold\"\npost_fault_time = 100.0\n"});
  }
  // The estimator's laws (tests/test_cpp_unit.py: the 1 kHz filter of the default joint):
  // law 8 at 1 kHz on 3 joints with process and sensor noise and the watchdog on C xhat; law 9
  // at 100 Hz with the card at 1 kHz, a NaN between control ticks (card sample 7005) held.
  {
    cases.push_back({"lq_estimated_1khz", "no_alloc_lq_estimated.lqt",
                     "[plant]\nkind = \"hydraulic\"\naxes = 3\nsense = \"estimate\"\n[card]\nrate_hz = 1000\n"
                     "noise_std = 1e-4\nadc_quantum = 1e-5\ndisturbance_std = 0.01\n[controller]\nrate_hz = 1000\n"
                     "at_end = \"hold\"\n[faults]\nwatchdog_limit = 10.0\n"});
    cases.push_back({"p_estimated_card_1khz", "no_alloc_p_estimated.lqt",
                     "[plant]\nkind = \"hydraulic\"\naxes = 2\n[card]\nrate_hz = 1000\nnoise_std = 1e-4\n"
                     "[[card.fault]]\nkind = \"nan\"\ntick = 7005\n[controller]\nrate_hz = 100\n"
                     "[faults]\nreaction = \"hold\"\npost_fault_time = 100.0\n", 700});
  }
  // Preview (law 6): the feedforward from the kernel and the table's r (held past the end),
  // in float64 and float32; the reference streamed from a file (read ahead between ticks,
  // held after its end line); a stream that runs dry (no end line: the dry fault, stop).
  {
    const std::string plant = "[plant]\nkind = \"hydraulic\"\naxes = 3\n[controller]\nrate_hz = 100\n";
    cases.push_back({"preview_table_r", "no_alloc_preview.lqt", plant});
    cases.push_back({"preview_table_r_float32", "no_alloc_preview32.lqt", plant});
    for (const bool ended : {true, false}) {
      const std::string path = dir + (ended ? "/stream.txt" : "/stream_dry.txt");
      std::FILE* f = std::fopen(path.c_str(), "w");
      if (!check(f != nullptr, "the reference stream file is written")) break;
      const int samples = ended ? 3000 : 2000;
      for (int k = 0; k < samples; ++k) {
        for (int j = 0; j < 3; ++j) std::fprintf(f, "%s%.17g", j ? " " : "", 0.3 * std::sin(0.7 * (j + 1) * k * 0.01));
        std::fputc('\n', f);
      }
      if (ended) std::fputs("end\n", f);
      std::fclose(f);
      streamed.push_back({Case{ended ? "preview_streamed" : "preview_stream_runs_dry", "no_alloc_preview.lqt",
                               plant + "[faults]\npost_fault_time = 100.0\n", ended ? -1 : 2000 - 60 + 1},
                          path});
    }
  }
  // Constrained (law 7): u = u*_k + G_k (x - x*_k) with per-sample gains, float64 and float32,
  // held past the end; a valve limit the law's outputs reach on the way.
  for (const auto& [name, table] : {std::pair{"constrained_state_feedback", "no_alloc_constrained.lqt"},
                                     std::pair{"constrained_float32", "no_alloc_constrained32.lqt"}}) {
    cases.push_back({name, table,
                     "[plant]\nkind = \"hydraulic\"\naxes = 3\nsense = \"state\"\nv_max = 1.0\n"
                     "[controller]\nrate_hz = 100\nat_end = \"hold\"\n[faults]\nwatchdog_limit = 10.0\n"});
  }
  // Compact tables: constant G, then the gain segment from sample 2500; the watchdog on y_opt.
  cases.push_back({"compact_gain_segment", "no_alloc_compact.lqt",
                   "[plant]\nkind = \"hydraulic\"\naxes = 3\nsense = \"state\"\n[controller]\nrate_hz = 100\n"
                   "at_end = \"hold\"\n[faults]\nwatchdog_limit = 10.0\n"});
  // Law 10 (computed torque on the URDF chain, 1 kHz RK4 plant) through the controller: task space
  // (3 axes, the null-space term on the 4 free joints) and joint space (7 axes, the wave).
  // (1000 ticks: each is 10 RK4 sub-steps of the 7-joint dynamics, slow under the sanitizers)
  cases.push_back({"urdf_task_space_7_joints", "no_alloc_urdf_task.lqt", urdf_plant_toml(3), -1, 1000});
  cases.push_back({"urdf_joint_space_7_joints", "no_alloc_urdf_joint.lqt", urdf_plant_toml(7), -1, 1000});
  urdf_model_case();
  for (const Case& c : cases) run_case(c, dir, c.ticks > 0 ? c.ticks : ticks);
  for (const auto& [c, path] : streamed) run_case(c, dir, ticks, path);
  const std::string cmd = "rm -rf " + dir;
  check(std::system(cmd.c_str()) == 0, "the temporary directory is removed");
  return lqtrack::test::finish("test_no_alloc");
}

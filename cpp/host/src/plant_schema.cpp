// The PLANT.toml schema rows. A key's range, default and doc are written here once.
#include "lqtrack/plant_schema.hpp"

#include <cmath>
#include <cstring>
#include <limits>

namespace lqtrack {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kNone = std::numeric_limits<double>::quiet_NaN();

constexpr const char* kLinearKinds = "hydraulic single_integrator double_integrator lti";

using T = KeyType;
using S = KeyShape;

// section, name, kinds, type, shape, lo, hi, lo_open, hi_open, allow_inf, required, default,
// default text, choices, expected, unit, doc
const SchemaKey kSchema[] = {
    // [plant], every kind
    {"plant", "kind", "", T::kString, S::kOne, 0, 0, false, false, false, true, kNone, "—",
     "hydraulic single_integrator double_integrator lti two_link_arm urdf", "", "",
     "the plant model"},
    {"plant", "axes", "", T::kInteger, S::kOne, 1, 8, false, false, false, false, 1, "1", "",
     "an integer 1..8", "",
     "number of axes (joints). `two_link_arm`: must be 2 if given. `urdf`: the table's axes, "
     "nv (one per joint, joint space; the default) or 1..3 (task space)"},
    {"plant", "sense", kLinearKinds, T::kString, S::kOne, 0, 0, false, false, false, false, kNone,
     "`\"outputs\"`", "outputs state estimate", "", "",
     "what the sensors deliver: `\"outputs\"` (D x, the position, per axis: P laws `p_feedback`, "
     "`fixed_feedback`, `p_estimated`) or `\"state\"` (every state per axis: `lq_continuous`, "
     "`lq_discrete`) or `\"estimate\"` (the outputs; the controller feeds back the table's "
     "estimator's state: `lq_estimated`)"},
    {"plant", "x0", kLinearKinds, T::kNumber, S::kState, -kInf, kInf, false, false, false, false,
     0.0, "zeros", "", "a finite number", "state units",
     "initial state, an array of n numbers (every axis) or an array of `axes` such arrays"},
    {"plant", "model_mismatch", "", T::kBoolean, S::kOne, 0, 0, false, false, false, false, kNone,
     "false", "", "true or false", "",
     "`true`: run tables computed for another plant model (robustness studies); the log header "
     "then records both models. Otherwise such tables are refused"},
    // hydraulic
    {"plant", "omega_h", "hydraulic", T::kNumber, S::kPerAxis, 0, kInf, true, false, false, false,
     62.8, "62.8", "", "a finite number > 0", "rad/s", "undamped resonant frequency"},
    {"plant", "zeta", "hydraulic", T::kNumber, S::kPerAxis, 0, kInf, true, false, false, false,
     0.3, "0.3", "", "a finite number > 0", "", "relative damping"},
    {"plant", "K", "hydraulic single_integrator", T::kNumber, S::kPerAxis, 0, kInf, true, false,
     false, false, 1.0, "1.0", "", "a finite number > 0", "rad/s per valve unit",
     "velocity gain (hydraulic: K = K_v / D_m)"},
    {"plant", "v_max", "hydraulic", T::kNumber, S::kPerAxis, 0, kInf, true, false, true, false,
     kInf, "inf", "", "a number > 0 or inf", "valve units",
     "servovalve saturation \\|v\\| <= v_max"},
    {"plant", "asymmetry", "hydraulic", T::kNumber, S::kPerAxis, -1, 1, true, true, false, false,
     0.0, "0", "", "a number in (-1, 1)", "",
     "valve flow gain K(1+a) for v > 0, K(1-a) for v < 0"},
    // hydraulic: how the machine differs from the model (7)-(9) (robustness studies)
    {"plant", "dead_time", "hydraulic", T::kInteger, S::kPerAxis, 0, 2, false, false, false, false,
     0, "0", "", "an integer 0..2", "ticks",
     "pure delay of the valve signal: the command of tick k reaches the valve at tick k + "
     "dead_time"},
    {"plant", "friction", "hydraulic", T::kNumber, S::kPerAxis, 0, kInf, false, false, false,
     false, 0.0, "0", "", "a finite number >= 0", "valve units",
     "Coulomb friction, as the valve signal it takes to overcome it: the valve sees "
     "v - friction tanh(q' / friction_velocity), q' at the start of each sub-step of at most "
     "0.1 ms"},
    {"plant", "friction_velocity", "hydraulic", T::kNumber, S::kPerAxis, 0, kInf, true, false,
     false, false, 0.01, "0.01", "", "a finite number > 0", "rad/s",
     "velocity scale of the regularised Coulomb friction"},
    {"plant", "omega_2", "hydraulic", T::kNumber, S::kPerAxis, 0, kInf, true, false, true, false,
     kInf, "inf", "", "a number > 0 or inf", "rad/s",
     "unmodelled second resonance between actuator and measured link, l'' = omega_2^2 (q - l) - "
     "2 zeta_2 omega_2 l' (a 5th-order joint; the output is l; inf: none; every joint or none; "
     "needs sense = \"outputs\")"},
    {"plant", "zeta_2", "hydraulic", T::kNumber, S::kPerAxis, 0, kInf, true, false, false, false,
     0.05, "0.05", "", "a finite number > 0", "", "relative damping of the second resonance"},
    // lti
    {"plant", "A", "lti", T::kMatrix, S::kMatrix, -kInf, kInf, false, false, false, true, kNone,
     "—", "", "an array of n arrays of n numbers (n <= 8)", "", "x' = A x + B u"},
    {"plant", "B", "lti", T::kMatrix, S::kMatrix, -kInf, kInf, false, false, false, true, kNone,
     "—", "", "an array of n arrays of m numbers (m <= 4)", "", "input matrix"},
    {"plant", "D", "lti", T::kMatrix, S::kMatrix, -kInf, kInf, false, false, false, true, kNone,
     "—", "", "an array of p arrays of n numbers (p <= 4)", "", "y = D x"},
    // two_link_arm
    {"plant", "l1", "two_link_arm", T::kNumber, S::kOne, 0, kInf, true, false, false, false, 1.0,
     "1.0", "", "a finite number > 0", "m", "length of link 1"},
    {"plant", "l2", "two_link_arm", T::kNumber, S::kOne, 0, kInf, true, false, false, false, 1.0,
     "1.0", "", "a finite number > 0", "m", "length of link 2"},
    {"plant", "m1", "two_link_arm", T::kNumber, S::kOne, 0, kInf, true, false, false, false, 1.0,
     "1.0", "", "a finite number > 0", "kg", "mass of link 1"},
    {"plant", "m2", "two_link_arm", T::kNumber, S::kOne, 0, kInf, true, false, false, false, 1.0,
     "1.0", "", "a finite number > 0", "kg", "mass of link 2"},
    {"plant", "lc1", "two_link_arm", T::kNumber, S::kOne, 0, kInf, false, false, false, false, 0.5,
     "0.5", "", "a finite number >= 0", "m", "joint 1 to the centre of mass of link 1 (<= l1)"},
    {"plant", "lc2", "two_link_arm", T::kNumber, S::kOne, 0, kInf, false, false, false, false, 0.5,
     "0.5", "", "a finite number >= 0", "m", "joint 2 to the centre of mass of link 2 (<= l2)"},
    {"plant", "I1", "two_link_arm", T::kNumber, S::kOne, 0, kInf, false, false, false, false,
     0.0833, "0.0833", "", "a finite number >= 0", "kg m^2",
     "inertia of link 1 about its centre of mass"},
    {"plant", "I2", "two_link_arm", T::kNumber, S::kOne, 0, kInf, false, false, false, false,
     0.0833, "0.0833", "", "a finite number >= 0", "kg m^2",
     "inertia of link 2 about its centre of mass"},
    {"plant", "g", "two_link_arm", T::kNumber, S::kOne, 0, kInf, false, false, false, false, 9.81,
     "9.81", "", "a finite number >= 0", "m/s^2", "gravity along -y (0: none)"},
    {"plant", "viscous", "two_link_arm", T::kNumber, S::kPair, 0, kInf, false, false, false, false,
     0.0, "[0, 0]", "", "a finite number >= 0", "N m s/rad", "joint viscous friction"},
    {"plant", "coulomb", "two_link_arm", T::kNumber, S::kPair, 0, kInf, false, false, false, false,
     0.0, "[0, 0]", "", "a finite number >= 0", "N m", "joint Coulomb friction"},
    {"plant", "payload", "two_link_arm", T::kNumber, S::kOne, 0, kInf, false, false, false, false,
     0.0, "0", "", "a finite number >= 0", "kg", "point mass at the tip of link 2"},
    {"plant", "coulomb_velocity", "two_link_arm urdf", T::kNumber, S::kOne, 0, kInf, true, false, false,
     false, 0.01, "0.01", "", "a finite number > 0", "rad/s",
     "Coulomb friction regularised as coulomb tanh(q' / coulomb_velocity)"},
    {"plant", "tau_max", "two_link_arm urdf", T::kNumber, S::kPerJoint, 0, kInf, true, false, true,
     false, kInf, "inf", "", "a number > 0 or inf", "N m (N for a prismatic joint)",
     "actuator torque limit \\|tau_i\\| <= tau_max_i"},
    {"plant", "sub_rate", "two_link_arm urdf", T::kNumber, S::kOne, 1000, 1e6, false, false, false,
     false, 1000.0, "1000", "", "a number in [1000, 1e6] Hz", "Hz",
     "RK4 integrator rate; `sub_rate / controller.rate_hz` must be an integer"},
    {"plant", "q0", "two_link_arm urdf", T::kNumber, S::kJoints, -kInf, kInf, false, false, false,
     false, 0.0, "zeros", "", "a finite number", "rad (m)",
     "initial joint angles (`two_link_arm`: q1 from the x axis, q2 relative to link 1; `urdf`: "
     "in the model's joint order)"},
    {"plant", "qd0", "two_link_arm urdf", T::kNumber, S::kJoints, -kInf, kInf, false, false, false,
     false, 0.0, "zeros", "", "a finite number", "rad/s (m/s)", "initial joint velocities"},
    // urdf
    {"plant", "model", "urdf", T::kNumber, S::kValues, -kInf, kInf, false, false, false, true, kNone,
     "—", "", "an array of 20 + 33 nv finite numbers, nv = 1..8", "",
     "the arm: its URDF's exported model (docs/arms.md, \"The exported model\"; "
     "`lqtrack.model.urdf.load_arm(...).values()`); the card senses q then q' of every joint and "
     "drives one torque per joint"},
    // [card]
    {"card", "adc_quantum", "", T::kNumber, S::kPerInput, 0, kInf, false, false, false, false, 0.0,
     "0", "", "a finite number >= 0", "sensor units",
     "A/D or encoder resolution (0: none)"},
    {"card", "noise_std", "", T::kNumber, S::kPerInput, 0, kInf, false, false, false, false, 0.0,
     "0", "", "a finite number >= 0", "sensor units",
     "Gaussian measurement noise, standard deviation"},
    {"card", "adc_min", "", T::kNumber, S::kPerInput, -kInf, kInf, false, false, true, false,
     -kInf, "-inf", "", "a number (or -inf, inf)", "sensor units", "converter range, low end"},
    {"card", "adc_max", "", T::kNumber, S::kPerInput, -kInf, kInf, false, false, true, false, kInf,
     "inf", "", "a number (or -inf, inf)", "sensor units", "converter range, high end"},
    {"card", "dac_min", "", T::kNumber, S::kPerOutput, -kInf, kInf, false, false, true, false,
     -kInf, "-inf", "", "a number (or -inf, inf)", "actuator units", "D/A range, low end (<= 0)"},
    {"card", "dac_max", "", T::kNumber, S::kPerOutput, -kInf, kInf, false, false, true, false,
     kInf, "inf", "", "a number (or -inf, inf)", "actuator units", "D/A range, high end (>= 0)"},
    {"card", "dac_bits", "", T::kInteger, S::kPerOutput, 0, 24, false, false, false, false, 0, "0",
     "", "an integer 0..24", "bits", "D/A resolution (0: none; > 0 needs a finite range)"},
    {"card", "rate_hz", "", T::kNumber, S::kOne, 0, 1e6, true, false, false, false, kNone,
     "`controller.rate_hz`", "", "a number > 0 and <= 1e6 Hz", "Hz",
     "card sample rate: an integer multiple of `controller.rate_hz`, equal to 1 / est_period of "
     "a table with an estimator (laws `lq_estimated`, `p_estimated`), else equal to "
     "`controller.rate_hz`. The plant is stepped and the card samples at this rate"},
    {"card", "disturbance_std", "", T::kNumber, S::kPerOutput, 0, kInf, false, false, false, false,
     0.0, "0", "", "a finite number >= 0", "actuator units",
     "Gaussian disturbance added to what each D/A output delivers to the plant, drawn anew at "
     "every card sample (the process noise of the estimator's model)"},
    {"card", "seed", "", T::kInteger, S::kOne, 0, 9223372036854775807.0, false, false, false,
     false, 1, "1", "", "an integer >= 0", "",
     "noise generator seed: the same seed gives the same run bit for bit"},
    {"card", "fault", "", T::kTables, S::kEvents, 0, 0, false, false, false, false, kNone, "none",
     "", "[[card.fault]] tables", "", "fault injection events (up to 32)"},
    {"card", "stall", "", T::kTables, S::kEvents, 0, 0, false, false, false, false, kNone, "none",
     "", "[[card.stall]] tables", "", "bus stall events (up to 32)"},
    // [[card.fault]]
    {"card.fault", "kind", "", T::kString, S::kOne, 0, 0, false, false, false, true, kNone, "—",
     "nan inf -inf value offset stale", "", "",
     "`\"nan\"`, `\"inf\"`, `\"-inf\"` (the channel reads that), `\"value\"` (reads `value`), "
     "`\"offset\"` (true sample + `value`), `\"stale\"` (no fresh sample: the card's read() "
     "reports a dropout and the channel keeps its old value)"},
    {"card.fault", "tick", "", T::kInteger, S::kOne, 0, 1125899906842624.0, false, false, false,
     true, kNone, "—", "", "an integer >= 0", "ticks", "first tick of the event"},
    {"card.fault", "ticks", "", T::kInteger, S::kOne, 1, 1125899906842624.0, false, false, false,
     false, 1, "1", "", "an integer >= 1", "ticks", "number of ticks it lasts"},
    {"card.fault", "channel", "", T::kInteger, S::kOne, -1, 63, false, false, false, false, -1,
     "-1", "", "an input channel, or -1 for all", "", "input channel; -1 = every channel"},
    {"card.fault", "value", "", T::kNumber, S::kOne, -kInf, kInf, false, false, false, false, 0.0,
     "0", "", "a finite number", "sensor units", "for `value` and `offset`"},
    // [[card.stall]]
    {"card.stall", "tick", "", T::kInteger, S::kOne, 0, 1125899906842624.0, false, false, false,
     true, kNone, "—", "", "an integer >= 0", "ticks", "the card's sample at this tick takes ..."},
    {"card.stall", "seconds", "", T::kNumber, S::kOne, 0, 10, true, false, false, true, kNone, "—",
     "", "a number in (0, 10] s", "s", "... this long (the HIL loop waits before the tick)"},
    // [controller]
    {"controller", "rate_hz", "", T::kNumber, S::kOne, 0, 1e6, true, false, false, true, kNone,
     "—", "", "a number > 0 and <= 1e6, the controller rate in Hz", "Hz",
     "controller (and card) rate; the table's period T must equal 1 / rate_hz to 1e-9 relative"},
    {"controller", "delay", "", T::kBoolean, S::kOne, 0, 0, false, false, false, false, kNone,
     "false", "", "true or false", "",
     "one-sample computation delay: the output computed at tick k is written at tick k + 1 (zero "
     "at tick 0), as real I/O does"},
    {"controller", "at_end", "", T::kString, S::kOne, 0, 0, false, false, false, false, kNone,
     "`\"hold\"`", "hold stop repeat", "", "",
     "after the last table row: `\"hold\"` (the law keeps running on the last row: last "
     "reference, feedforward at its final value, no velocity term), `\"stop\"` (controlled stop "
     "as below, reported as the `end of tables` fault: the run exits non-zero), `\"repeat\"` (the "
     "tables are cyclic: row k mod N, velocity term across the wrap from row N-1 to row 0)"},
    {"controller", "u_max", "", T::kNumber, S::kPerOutput, 0, kInf, true, false, true, false, kInf,
     "inf", "", "a number > 0 or inf", "actuator units",
     "output limit \\|u_i\\| <= u_max_i applied by the controller (valve signal; joint torque for "
     "the arm)"},
    {"controller", "stop_decel", "", T::kNumber, S::kPerAxis, 0, kInf, true, false, false, false,
     1.0, "1.0", "", "a finite number > 0", "reference units/s^2",
     "deceleration of the reference in a controlled stop (task space m/s^2 for the arm)"},
    // [faults]
    {"faults", "reaction", "", T::kString, S::kOne, 0, 0, false, false, false, false, kNone,
     "`\"stop\"`", "zero hold stop", "", "",
     "reaction to any fault without its own key: `\"zero\"` (all outputs 0: valve closed, arm "
     "torque-free), `\"hold\"` (regulate to the output measured at the fault with the feedback "
     "gain only), `\"stop\"` (the reference decelerates to rest from its value and velocity at "
     "the fault with `stop_decel`, feedforward off, feedback only, then holds)"},
    {"faults", "sensor_reaction", "", T::kString, S::kOne, 0, 0, false, false, false, false, kNone,
     "`reaction`", "zero hold stop", "", "", "reaction to a sensor fault"},
    {"faults", "dropout_reaction", "", T::kString, S::kOne, 0, 0, false, false, false, false,
     kNone, "`reaction`", "zero hold stop", "", "", "reaction to a dropout fault"},
    {"faults", "watchdog_reaction", "", T::kString, S::kOne, 0, 0, false, false, false, false,
     kNone, "`reaction`", "zero hold stop", "", "", "reaction to a watchdog fault"},
    {"faults", "saturation_reaction", "", T::kString, S::kOne, 0, 0, false, false, false, false,
     kNone, "`reaction`", "zero hold stop", "", "", "reaction to a saturation fault"},
    {"faults", "overrun_reaction", "", T::kString, S::kOne, 0, 0, false, false, false, false,
     kNone, "`reaction`", "zero hold stop", "", "", "reaction to an overrun fault"},
    {"faults", "post_fault_time", "", T::kNumber, S::kOne, 0, 1e6, false, false, false, false, 0.5,
     "0.5", "", "a number in [0, 1e6] s", "s",
     "seconds the run continues in the safe state after a fault (so the log shows the reaction), "
     "then it ends and the executable exits non-zero"},
    {"faults", "sensor_limit", "", T::kNumber, S::kPerInput, 0, kInf, true, false, true, false,
     kInf, "inf", "", "a number > 0 or inf", "sensor units",
     "\\|y_i\\| beyond it (or non-finite) is a sensor fault"},
    {"faults", "dropout_limit", "", T::kInteger, S::kOne, 0, 1073741824.0, false, false, false,
     false, 0, "0", "", "an integer >= 0", "samples",
     "consecutive stale samples tolerated (the controller uses the stale value); one more is a "
     "dropout fault"},
    {"faults", "watchdog_limit", "", T::kNumber, S::kPerAxis, 0, kInf, true, false, false, false,
     kNone, "off", "", "a finite number > 0", "output units",
     "\\|y - y_opt\\| beyond it on any output is a watchdog fault; y_opt is the predicted optimal "
     "trajectory in the table (a table without it is refused when this key is set)"},
    {"faults", "saturation_time", "", T::kNumber, S::kOne, 0, 1e6, false, false, false, false,
     kNone, "off", "", "a number in [0, 1e6] s", "s",
     "an output at its `u_max` limit for more than this many seconds in a row is a saturation "
     "fault"},
    {"faults", "overrun_limit", "", T::kInteger, S::kOne, 0, 1073741824.0, false, false, false,
     false, 0, "0", "", "an integer >= 0", "ticks",
     "`--realtime` only: missed tick deadlines tolerated; one more is an overrun fault"},
};

const char* const kModelNames[kPlantModels] = {"hydraulic", "single_integrator",
                                               "double_integrator", "lti", "two_link_arm", "urdf"};

// Whether the space-separated list has the word.
bool has_word(const char* list, const char* word) {
  const std::size_t n = std::strlen(word);
  for (const char* p = list; *p;) {
    while (*p == ' ') ++p;
    const char* e = p;
    while (*e && *e != ' ') ++e;
    if (static_cast<std::size_t>(e - p) == n && std::strncmp(p, word, n) == 0) return true;
    p = e;
  }
  return false;
}

}  // namespace

const char* plant_model_name(PlantModel m) {
  const int i = static_cast<int>(m);
  return i >= 0 && i < kPlantModels ? kModelNames[i] : "unknown";
}

const SchemaKey* plant_schema(std::size_t& count) {
  count = sizeof kSchema / sizeof kSchema[0];
  return kSchema;
}

const SchemaKey* schema_key(const char* section, const char* name) {
  for (const SchemaKey& k : kSchema) {
    if (std::strcmp(k.section, section) == 0 && std::strcmp(k.name, name) == 0) return &k;
  }
  return nullptr;
}

bool schema_key_for(const SchemaKey& k, PlantModel m) {
  return k.kinds[0] == '\0' || has_word(k.kinds, plant_model_name(m));
}

bool schema_in_range(const SchemaKey& k, double x) {
  if (std::isnan(x)) return false;
  if (std::isinf(x)) return k.allow_inf && ((x > 0 && k.hi == kInf) || (x < 0 && k.lo == -kInf));
  if (k.lo_open ? !(x > k.lo) : !(x >= k.lo)) return false;
  if (k.hi_open ? !(x < k.hi) : !(x <= k.hi)) return false;
  return true;
}

}  // namespace lqtrack

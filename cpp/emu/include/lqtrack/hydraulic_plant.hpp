// Emulated hydraulic robot: J independent hydraulic joints (7)-(9), each driven through a
// servovalve with saturation |v| <= v_max and an optional asymmetry (flow gain K(1+a) for v > 0,
// K(1-a) for v < 0: the valve imperfection the paper blames for the small deviation when
// r' > 0). The valve signal is constant over a tick, so each tick is an exact ZOH step.
//
// The machine can differ from the model (7)-(9) the tables are computed for, as a real one does:
// a pure delay of the valve signal (dead_time ticks), Coulomb friction as the valve signal it
// takes to overcome it (friction tanh(q'/friction_velocity), re-evaluated at the start of
// every sub-step of at most kFrictionSubstep: a tick is then that many exact ZOH sub-steps, so
// the friction follows the velocity through a reversal instead of chattering at the tick
// rate), and an unmodelled second resonance between the
// actuator and the measured link, l'' = omega_2^2 (z1 - l) - 2 zeta_2 omega_2 l' (a 5th-order
// joint whose output is l; still an exact ZOH step).
#pragma once

#include <cstdint>
#include <limits>

#include "lqtrack/linear_plant.hpp"

namespace lqtrack {

struct HydraulicJointParams {
  double omega_h = 62.8;  // undamped resonant frequency, rad/s (> 0)
  double zeta = 0.3;      // relative damping (> 0; the paper: usually 0.2 < zeta < 0.7)
  double K = 1.0;         // velocity gain K = K_v / D_m, rad/s per unit valve signal (> 0)
  double v_max = std::numeric_limits<double>::infinity();  // valve saturation (> 0)
  double asymmetry = 0.0;  // a in (-1, 1): gain K(1+a) for v > 0, K(1-a) for v < 0
  double z0[3] = {0.0, 0.0, 0.0};  // initial (q, q', q'')
  int dead_time = 0;              // pure delay of the valve signal, ticks, 0..kMaxDeadTime
  double friction = 0.0;          // Coulomb friction, valve units (>= 0)
  double friction_velocity = 0.01;  // rad/s (> 0): friction regularised as tanh(q' / this)
  double omega_2 = std::numeric_limits<double>::infinity();  // second resonance, rad/s; inf: none
  double zeta_2 = 0.05;           // its relative damping (> 0)
};

constexpr int kMaxDeadTime = 2;  // ticks
// With friction, the longest span it is held over (a 100 Hz tick: 100 sub-steps): short
// against the time the velocity takes to cross the tanh's width at any friction a valve meets.
constexpr double kFrictionSubstep = 1e-4;  // s

struct HydraulicParams {
  int joints = 1;                           // J, 1..kMaxAxes
  HydraulicJointParams joint[kMaxAxes] = {};  // joint[0..joints)
  double T = 0.01;                          // controller period, s
  double t0 = 0.0;
  SenseMode sense = SenseMode::kOutputs;    // z1 per joint, or (z1, z2, z3) per joint
};

class HydraulicPlant : public Plant {
 public:
  // Messages name keys as `<prefix>.<name>`, with "(joint j)" when there are several joints.
  Status configure(const HydraulicParams& p, Error& err, const char* prefix = "plant.hydraulic");

  int inputs() const override { return lin_.inputs(); }
  int sensors() const override { return lin_.sensors(); }
  int outputs() const override { return lin_.outputs(); }
  void step(const double* v) override;  // valve signals, one per joint
  void sense(double* y) const override { lin_.sense(y); }
  void true_outputs(double* y) const override { lin_.true_outputs(y); }
  double time() const override { return t0_ + static_cast<double>(ticks_) * T_; }

  void reset();
  std::int64_t steps() const { return ticks_; }
  int substeps() const { return substeps_; }  // ZOH sub-steps per tick (1 without friction)
  const LinearPlant& linear() const { return lin_; }
  // The valve: saturation then asymmetric gain factor, as applied to joint j's signal.
  double valve(int joint, double v) const;

 private:
  LinearPlant lin_;
  double v_max_[kMaxAxes] = {};
  double gain_pos_[kMaxAxes] = {};  // 1 + a, for v > 0
  double gain_neg_[kMaxAxes] = {};  // 1 - a, for v < 0
  int dead_time_[kMaxAxes] = {};
  double pending_[kMaxAxes][kMaxDeadTime] = {};  // commands not yet applied, oldest last
  double friction_[kMaxAxes] = {};
  double friction_velocity_[kMaxAxes] = {};
  bool resonance_ = false;  // 5 states per joint: (z1, z2, z3, l, l')
  int substeps_ = 1;
  double T_ = 0.0, t0_ = 0.0;
  std::int64_t ticks_ = 0;
};

}  // namespace lqtrack

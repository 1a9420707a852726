#include "lqtrack/hydraulic_plant.hpp"

#include <cmath>
#include <cstdio>

namespace lqtrack {

namespace {

// States 4, 5 = (l, l'): the measured link behind a second mode on the actuator's angle z1,
// starting where the actuator starts.
void add_link_resonance(LtiAxisParams& a, double w2, double z2) {
  a.n = 5;
  a.A[3][4] = 1.0;
  a.A[4][0] = w2 * w2;
  a.A[4][3] = -w2 * w2;
  a.A[4][4] = -2.0 * z2 * w2;
  a.D[0][0] = 0.0;
  a.D[0][3] = 1.0;
  a.x0[3] = a.x0[0];
  a.x0[4] = a.x0[1];
}

}  // namespace

Status HydraulicPlant::configure(const HydraulicParams& p, Error& err, const char* prefix) {
  if (p.joints < 1 || p.joints > kMaxAxes) {
    return err.set(Status::kConfigRange, "%s.joints = %d, expected 1..%d", prefix, p.joints, kMaxAxes);
  }
  LinearPlantParams lp;
  lp.axes = p.joints;
  lp.T = p.T;
  lp.t0 = p.t0;
  lp.sense = p.sense;
  for (int j = 0; j < p.joints; ++j) {
    const HydraulicJointParams& h = p.joint[j];
    char where[24] = "";
    if (p.joints > 1) std::snprintf(where, sizeof where, " (joint %d)", j);
    if (!(h.omega_h > 0.0) || !std::isfinite(h.omega_h)) {
      return err.set(Status::kConfigRange, "%s.omega_h = %.15g%s, expected a finite value > 0", prefix,
                     h.omega_h, where);
    }
    if (!(h.zeta > 0.0) || !std::isfinite(h.zeta)) {
      return err.set(Status::kConfigRange, "%s.zeta = %.15g%s, expected a finite value > 0", prefix,
                     h.zeta, where);
    }
    if (!(h.K > 0.0) || !std::isfinite(h.K)) {
      return err.set(Status::kConfigRange, "%s.K = %.15g%s, expected a finite value > 0", prefix, h.K,
                     where);
    }
    if (!(h.v_max > 0.0)) {  // +inf allowed: no saturation
      return err.set(Status::kConfigRange, "%s.v_max = %.15g%s, expected > 0 (inf for none)", prefix,
                     h.v_max, where);
    }
    if (!(h.asymmetry > -1.0 && h.asymmetry < 1.0)) {
      return err.set(Status::kConfigRange, "%s.asymmetry = %.15g%s, expected -1 < a < 1", prefix,
                     h.asymmetry, where);
    }
    if (h.dead_time < 0 || h.dead_time > kMaxDeadTime) {
      return err.set(Status::kConfigRange, "%s.dead_time = %d%s, expected 0..%d ticks", prefix,
                     h.dead_time, where, kMaxDeadTime);
    }
    if (!(h.friction >= 0.0) || !std::isfinite(h.friction)) {
      return err.set(Status::kConfigRange, "%s.friction = %.15g%s, expected a finite value >= 0",
                     prefix, h.friction, where);
    }
    if (!(h.friction_velocity > 0.0) || !std::isfinite(h.friction_velocity)) {
      return err.set(Status::kConfigRange,
                     "%s.friction_velocity = %.15g%s, expected a finite value > 0", prefix,
                     h.friction_velocity, where);
    }
    if (!(h.omega_2 > 0.0)) {  // +inf: no second resonance
      return err.set(Status::kConfigRange, "%s.omega_2 = %.15g%s, expected > 0 (inf for none)",
                     prefix, h.omega_2, where);
    }
    if (!(h.zeta_2 > 0.0) || !std::isfinite(h.zeta_2)) {
      return err.set(Status::kConfigRange, "%s.zeta_2 = %.15g%s, expected a finite value > 0",
                     prefix, h.zeta_2, where);
    }
    if (std::isfinite(h.omega_2) != std::isfinite(p.joint[0].omega_2)) {
      return err.set(Status::kConfigRange,
                     "%s.omega_2 = %.15g%s, expected a second resonance on every joint or on none",
                     prefix, h.omega_2, where);
    }
    if (std::isfinite(h.omega_2) && p.sense == SenseMode::kState) {
      return err.set(Status::kConfigRange,
                     "%s.omega_2 = %.15g%s: a second resonance needs sense = \"outputs\" (its "
                     "states are not the model's)", prefix, h.omega_2, where);
    }
    for (int i = 0; i < 3; ++i) {
      if (!std::isfinite(h.z0[i])) {
        return err.set(Status::kConfigRange, "%s.z0[%d] = %.15g%s, expected a finite value", prefix, i,
                       h.z0[i], where);
      }
    }
    lp.axis[j] = hydraulic_axis(h.omega_h, h.zeta, h.K);
    for (int i = 0; i < 3; ++i) lp.axis[j].x0[i] = h.z0[i];
    if (std::isfinite(h.omega_2)) add_link_resonance(lp.axis[j], h.omega_2, h.zeta_2);
  }
  bool friction = false;
  for (int j = 0; j < p.joints; ++j) friction = friction || p.joint[j].friction > 0.0;
  // T > 0 and finite is checked by the linear plant; a ceil of at most 1e6 (T <= 100 s)
  int sub = 1;
  if (friction && p.T > kFrictionSubstep && p.T <= 100.0) {
    sub = static_cast<int>(std::ceil(p.T / kFrictionSubstep - 1e-9));
  }
  lp.T = p.T / sub;
  if (lin_.configure(lp, err, prefix) != Status::kOk) return err.status;
  substeps_ = sub;
  T_ = p.T;
  t0_ = p.t0;
  for (int j = 0; j < kMaxAxes; ++j) {
    const double a = j < p.joints ? p.joint[j].asymmetry : 0.0;
    v_max_[j] = j < p.joints ? p.joint[j].v_max : 0.0;
    gain_pos_[j] = 1.0 + a;
    gain_neg_[j] = 1.0 - a;
    dead_time_[j] = j < p.joints ? p.joint[j].dead_time : 0;
    friction_[j] = j < p.joints ? p.joint[j].friction : 0.0;
    friction_velocity_[j] = j < p.joints ? p.joint[j].friction_velocity : 1.0;
  }
  resonance_ = std::isfinite(p.joint[0].omega_2);
  reset();
  return Status::kOk;
}

void HydraulicPlant::reset() {
  lin_.reset();
  ticks_ = 0;
  for (auto& q : pending_) {
    for (double& v : q) v = 0.0;  // the valve was closed before step 0
  }
}

namespace {

// B carries K, so scaling the saturated signal by (1 +- a) gives the flow gain K(1 +- a).
inline double valve_signal(double v, double vm, double gain_pos, double gain_neg) {
  const double vs = v > vm ? vm : (v < -vm ? -vm : v);
  return vs > 0.0 ? vs * gain_pos : vs * gain_neg;
}

}  // namespace

double HydraulicPlant::valve(int joint, double v) const {
  return valve_signal(v, v_max_[joint], gain_pos_[joint], gain_neg_[joint]);
}

void HydraulicPlant::step(const double* v) {
  double vv[kMaxAxes];  // the valve's signal over the tick, before friction
  const int J = lin_.axes();
  for (int j = 0; j < J; ++j) {
    double cmd = v[j];
    const int d = dead_time_[j];
    if (d > 0) {  // the command of tick k reaches the valve at tick k + d
      const double now = cmd;
      cmd = pending_[j][d - 1];
      for (int i = d - 1; i > 0; --i) pending_[j][i] = pending_[j][i - 1];
      pending_[j][0] = now;
    }
    vv[j] = valve_signal(cmd, v_max_[j], gain_pos_[j], gain_neg_[j]);
  }
  double ve[kMaxAxes];
  for (int s = 0; s < substeps_; ++s) {
    for (int j = 0; j < J; ++j) {
      ve[j] = vv[j];
      if (friction_[j] > 0.0) {  // the signal the friction takes, at the sub-step's velocity
        ve[j] -= friction_[j] * std::tanh(lin_.state(j)[1] / friction_velocity_[j]);
      }
    }
    lin_.step(ve);
  }
  ++ticks_;
}

}  // namespace lqtrack

#include "lqtrack/hydraulic_plant.hpp"

#include <cmath>
#include <cstdio>

namespace lqtrack {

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
    for (int i = 0; i < 3; ++i) {
      if (!std::isfinite(h.z0[i])) {
        return err.set(Status::kConfigRange, "%s.z0[%d] = %.15g%s, expected a finite value", prefix, i,
                       h.z0[i], where);
      }
    }
    lp.axis[j] = hydraulic_axis(h.omega_h, h.zeta, h.K);
    for (int i = 0; i < 3; ++i) lp.axis[j].x0[i] = h.z0[i];
  }
  if (lin_.configure(lp, err, prefix) != Status::kOk) return err.status;
  for (int j = 0; j < kMaxAxes; ++j) {
    const double a = j < p.joints ? p.joint[j].asymmetry : 0.0;
    v_max_[j] = j < p.joints ? p.joint[j].v_max : 0.0;
    gain_pos_[j] = 1.0 + a;
    gain_neg_[j] = 1.0 - a;
  }
  return Status::kOk;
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
  double ve[kMaxAxes];
  const int J = lin_.axes();
  for (int j = 0; j < J; ++j) ve[j] = valve_signal(v[j], v_max_[j], gain_pos_[j], gain_neg_[j]);
  lin_.step(ve);
}

}  // namespace lqtrack

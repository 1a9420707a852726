#include "lqtrack/arm_plant.hpp"

#include <cmath>

namespace lqtrack {

namespace {

// q'' from (1): M(q) q'' = n(q, q') + tau; M is 2x2 symmetric positive definite.
Vec2 acceleration(const ArmTerms& a, const Vec2& q, const Vec2& qd, const Vec2& tau) {
  Mat2 M;
  Vec2 n;
  arm_dynamics(a, q, qd, M, n);
  const Vec2 rhs = n + tau;
  const double det = M(0, 0) * M(1, 1) - M(0, 1) * M(1, 0);
  return Vec2((M(1, 1) * rhs(0) - M(0, 1) * rhs(1)) / det, (M(0, 0) * rhs(1) - M(1, 0) * rhs(0)) / det);
}

}  // namespace

Status ArmPlant::configure(const ArmPlantParams& p, Error& err, const char* prefix) {
  substeps_ = 0;
  if (arm_validate(p.arm, prefix, err) != Status::kOk) return err.status;
  for (int i = 0; i < 2; ++i) {
    if (!(p.tau_max[i] > 0.0)) {
      return err.set(Status::kConfigRange, "%s.tau_max[%d] = %.15g, expected > 0 (inf for none)", prefix,
                     i, p.tau_max[i]);
    }
    if (!std::isfinite(p.q0[i]) || !std::isfinite(p.qd0[i])) {
      return err.set(Status::kConfigRange, "%s.q0[%d], qd0[%d] = %.15g, %.15g, expected finite values",
                     prefix, i, i, p.q0[i], p.qd0[i]);
    }
  }
  if (!(p.T > 0.0) || !std::isfinite(p.T)) {
    return err.set(Status::kConfigRange, "%s.T = %.15g, expected a finite period > 0", prefix, p.T);
  }
  if (!std::isfinite(p.t0)) {
    return err.set(Status::kConfigRange, "%s.t0 = %.15g, expected a finite time", prefix, p.t0);
  }
  if (!(p.sub_rate >= 1000.0) || !std::isfinite(p.sub_rate)) {
    return err.set(Status::kConfigRange, "%s.sub_rate = %.15g, expected a finite rate >= 1000 Hz", prefix,
                   p.sub_rate);
  }
  const double ratio = p.T * p.sub_rate;
  const double steps = std::round(ratio);
  if (std::fabs(ratio - steps) > 1e-9 * ratio || steps > 1e6) {
    return err.set(Status::kConfigRange,
                   "%s.sub_rate = %.15g, expected an integer multiple (at most 1e6) of 1/T = %.15g Hz",
                   prefix, p.sub_rate, 1.0 / p.T);
  }
  arm_ = p.arm;
  terms_ = arm_terms(p.arm);
  tau_max_[0] = p.tau_max[0];
  tau_max_[1] = p.tau_max[1];
  T_ = p.T;
  t0_ = p.t0;
  substeps_ = static_cast<int>(steps);
  h_ = p.T / steps;
  q0_ = Vec2(p.q0[0], p.q0[1]);
  qd0_ = Vec2(p.qd0[0], p.qd0[1]);
  reset();
  return Status::kOk;
}

void ArmPlant::reset() {
  k_ = 0;
  q_ = q0_;
  qd_ = qd0_;
}

void ArmPlant::step(const double* tau_in) {
  Vec2 tau;
  for (int i = 0; i < 2; ++i) {
    const double t = tau_in[i], lim = tau_max_[i];
    tau(i) = t > lim ? lim : (t < -lim ? -lim : t);
  }
  // Classical RK4 on (q, q'), torque held over the period (ZOH from the D/A).
  const double h = h_;
  for (int s = 0; s < substeps_; ++s) {
    const Vec2 k1q = qd_;
    const Vec2 k1v = acceleration(terms_, q_, qd_, tau);
    const Vec2 k2q = qd_ + 0.5 * h * k1v;
    const Vec2 k2v = acceleration(terms_, q_ + 0.5 * h * k1q, k2q, tau);
    const Vec2 k3q = qd_ + 0.5 * h * k2v;
    const Vec2 k3v = acceleration(terms_, q_ + 0.5 * h * k2q, k3q, tau);
    const Vec2 k4q = qd_ + h * k3v;
    const Vec2 k4v = acceleration(terms_, q_ + h * k3q, k4q, tau);
    q_ += (h / 6.0) * (k1q + 2.0 * k2q + 2.0 * k3q + k4q);
    qd_ += (h / 6.0) * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
  }
  ++k_;
}

void ArmPlant::sense(double* y) const {
  y[0] = q_(0);
  y[1] = q_(1);
  y[2] = qd_(0);
  y[3] = qd_(1);
}

void ArmPlant::true_outputs(double* y) const {
  const Vec2 p = arm_tip(arm_, q_);
  y[0] = p(0);
  y[1] = p(1);
}

}  // namespace lqtrack

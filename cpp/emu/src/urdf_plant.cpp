#include "lqtrack/urdf_plant.hpp"

#include <Eigen/Cholesky>
#include <cmath>

namespace lqtrack {

Status UrdfPlant::configure(const UrdfPlantParams& p, Error& err, const char* prefix) {
  substeps_ = 0;
  const UrdfModel& m = p.model;
  if (m.nv < 1 || m.nv > kMaxUrdfJoints) {
    return err.set(Status::kConfigRange, "%s.model: nv = %d, expected 1..%d", prefix, m.nv, kMaxUrdfJoints);
  }
  for (int i = 0; i < m.nv; ++i) {
    const double lim = p.tau_max[i] > 0.0 ? p.tau_max[i] : m.joints[i].effort;
    if (!(lim > 0.0) || std::isnan(p.tau_max[i]) || p.tau_max[i] < 0.0) {
      return err.set(Status::kConfigRange,
                     "%s.tau_max[%d] = %.15g, expected > 0 (or 0 for the URDF effort, here %.15g, which "
                     "must then be > 0)",
                     prefix, i, p.tau_max[i], m.joints[i].effort);
    }
    if (!std::isfinite(p.q0[i]) || !std::isfinite(p.qd0[i])) {
      return err.set(Status::kConfigRange, "%s.q0[%d], qd0[%d] = %.15g, %.15g, expected finite values", prefix,
                     i, i, p.q0[i], p.qd0[i]);
    }
    tau_max_[i] = lim;
  }
  if (!(p.coulomb_velocity > 0.0) || !std::isfinite(p.coulomb_velocity)) {
    return err.set(Status::kConfigRange, "%s.coulomb_velocity = %.15g, expected a finite value > 0", prefix,
                   p.coulomb_velocity);
  }
  if (!(p.T > 0.0) || !std::isfinite(p.T) || !std::isfinite(p.t0)) {
    return err.set(Status::kConfigRange, "%s.T = %.15g, t0 = %.15g, expected a finite period > 0 and time",
                   prefix, p.T, p.t0);
  }
  if (!(p.sub_rate >= 1000.0) || !std::isfinite(p.sub_rate)) {
    return err.set(Status::kConfigRange, "%s.sub_rate = %.15g, expected a finite rate >= 1000 Hz", prefix,
                   p.sub_rate);
  }
  const double ratio = p.T * p.sub_rate, steps = std::round(ratio);
  if (std::fabs(ratio - steps) > 1e-9 * ratio || steps > 1e6) {
    return err.set(Status::kConfigRange,
                   "%s.sub_rate = %.15g, expected an integer multiple (at most 1e6) of 1/T = %.15g Hz", prefix,
                   p.sub_rate, 1.0 / p.T);
  }
  model_ = m;
  vc_ = p.coulomb_velocity;
  T_ = p.T;
  t0_ = p.t0;
  substeps_ = static_cast<int>(steps);
  h_ = p.T / steps;
  q0_.setZero(m.nv);
  qd0_.setZero(m.nv);
  for (int i = 0; i < m.nv; ++i) q0_(i) = p.q0[i], qd0_(i) = p.qd0[i];
  reset();
  return Status::kOk;
}

void UrdfPlant::reset() {
  k_ = 0;
  q_ = q0_;
  qd_ = qd0_;
}

void UrdfPlant::acceleration(const UrdfVec& q, const UrdfVec& qd, const UrdfVec& tau, UrdfVec& qdd) const {
  UrdfPose pose;
  urdf_pose(model_, q.data(), pose);
  UrdfMat M;
  UrdfVec b, f;
  urdf_inertia(model_, pose, M);
  urdf_bias(model_, pose, qd.data(), b);
  urdf_friction(model_, qd.data(), vc_, f);
  const Eigen::LDLT<UrdfMat> ldlt(M);  // M symmetric positive definite
  qdd = ldlt.solve(UrdfVec(tau - b - f));
}

void UrdfPlant::step(const double* tau_in) {
  const int nv = model_.nv;
  UrdfVec tau(nv);
  for (int i = 0; i < nv; ++i) {
    const double t = tau_in[i], lim = tau_max_[i];
    tau(i) = t > lim ? lim : (t < -lim ? -lim : t);
  }
  const double h = h_;
  UrdfVec k1v(nv), k2v(nv), k3v(nv), k4v(nv);
  for (int s = 0; s < substeps_; ++s) {
    const UrdfVec k1q = qd_;
    acceleration(q_, qd_, tau, k1v);
    const UrdfVec k2q = qd_ + 0.5 * h * k1v;
    acceleration(UrdfVec(q_ + 0.5 * h * k1q), k2q, tau, k2v);
    const UrdfVec k3q = qd_ + 0.5 * h * k2v;
    acceleration(UrdfVec(q_ + 0.5 * h * k2q), k3q, tau, k3v);
    const UrdfVec k4q = qd_ + h * k3v;
    acceleration(UrdfVec(q_ + h * k3q), k4q, tau, k4v);
    q_ += (h / 6.0) * (k1q + 2.0 * k2q + 2.0 * k3q + k4q);
    qd_ += (h / 6.0) * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
  }
  ++k_;
}

void UrdfPlant::sense(double* y) const {
  for (int i = 0; i < model_.nv; ++i) y[i] = q_(i), y[model_.nv + i] = qd_(i);
}

void UrdfPlant::true_outputs(double* y) const {
  UrdfPose pose;
  urdf_pose(model_, q_.data(), pose);
  for (int i = 0; i < 3; ++i) y[i] = pose.frame_p(i);
  for (int i = 0; i < model_.nv; ++i) y[3 + i] = q_(i);
}

double UrdfPlant::energy() const {
  UrdfPose pose;
  urdf_pose(model_, q_.data(), pose);
  UrdfMat M;
  urdf_inertia(model_, pose, M);
  double potential = 0.0;
  for (int i = 0; i < model_.nv; ++i) potential -= model_.joints[i].mass * model_.gravity.dot(pose.c[i]);
  return 0.5 * qd_.dot(M * qd_) + potential;
}

}  // namespace lqtrack

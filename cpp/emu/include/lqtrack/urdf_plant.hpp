// Emulated URDF arm: M(q) q'' = tau - b(q, q') - f(q') with the arm's model (urdf_model.hpp; the
// true arm, which may differ from the controller's model), |tau_i| clamped to the URDF effort limits (or
// tau_max), integrated like the 2-link arm plant: classical RK4 at a sub-rate >= 1 kHz, the
// torque held over the period. Sensors: q then q' (nv each). True outputs: the frame origin
// (x, y, z in the base frame), then the joint angles q (what a task or a joint axis measures).
#pragma once

#include <cstdint>

#include "lqtrack/plant.hpp"
#include "lqtrack/urdf_model.hpp"

namespace lqtrack {

struct UrdfPlantParams {
  UrdfModel model;
  double tau_max[kMaxUrdfJoints] = {};  // > 0; 0 takes the URDF's effort (which must be > 0)
  double coulomb_velocity = 0.01;       // rad/s, friction tanh scale
  double T = 0.01, t0 = 0.0, sub_rate = 1000.0;
  double q0[kMaxUrdfJoints] = {}, qd0[kMaxUrdfJoints] = {};
};

class UrdfPlant : public Plant {
 public:
  Status configure(const UrdfPlantParams& p, Error& err, const char* prefix = "plant");

  int inputs() const override { return model_.nv; }
  int sensors() const override { return 2 * model_.nv; }
  int outputs() const override { return 3 + model_.nv; }
  void step(const double* tau) override;
  void sense(double* y) const override;
  void true_outputs(double* y) const override;
  double time() const override { return t0_ + static_cast<double>(k_) * T_; }

  void reset();
  const UrdfVec& q() const { return q_; }
  const UrdfVec& qd() const { return qd_; }
  const UrdfModel& model() const { return model_; }
  // Kinetic plus potential energy (potential -sum m_i g . c_i), J.
  double energy() const;
  int substeps() const { return substeps_; }

 private:
  void acceleration(const UrdfVec& q, const UrdfVec& qd, const UrdfVec& tau, UrdfVec& qdd) const;

  UrdfModel model_;
  double tau_max_[kMaxUrdfJoints] = {};
  double vc_ = 0.01, T_ = 0.0, t0_ = 0.0, h_ = 0.0;
  int substeps_ = 0;
  std::int64_t k_ = 0;
  UrdfVec q_, qd_, q0_, qd0_;
};

}  // namespace lqtrack

// Emulated 2-link planar arm: M(q) q'' = n(q, q') + tau (1) with the true parameters (payload,
// friction), torque limits, integrated by fixed-step RK4 at a sub-rate of at least 1 kHz.
// Sensors: q1, q2 (encoders), q1', q2' (tachometers). True outputs: the tip position (x, y).
#pragma once

#include <cstdint>
#include <limits>

#include "lqtrack/arm_model.hpp"
#include "lqtrack/plant.hpp"

namespace lqtrack {

struct ArmPlantParams {
  ArmParams arm;  // the true arm (the controller's model, from the table, may differ)
  double tau_max[2] = {std::numeric_limits<double>::infinity(),
                       std::numeric_limits<double>::infinity()};  // |tau_i| <= tau_max[i] (> 0)
  double T = 0.01;          // controller period, s
  double t0 = 0.0;
  double sub_rate = 1000.0;  // integrator rate, Hz: >= 1000 and T * sub_rate an integer
  double q0[2] = {0.0, 0.0};   // initial joint angles, rad (q1 from the x axis, q2 relative)
  double qd0[2] = {0.0, 0.0};  // initial joint velocities, rad/s
};

class ArmPlant : public Plant {
 public:
  Status configure(const ArmPlantParams& p, Error& err, const char* prefix = "plant.arm");

  int inputs() const override { return 2; }
  int sensors() const override { return 4; }
  int outputs() const override { return 2; }
  void step(const double* tau) override;  // tau clamped to the limits, held over the period
  void sense(double* y) const override;   // q1, q2, q1', q2'
  void true_outputs(double* y) const override;  // tip x, y
  double time() const override { return t0_ + static_cast<double>(k_) * T_; }

  void reset();
  std::int64_t steps() const { return k_; }
  int substeps() const { return substeps_; }
  const Vec2& q() const { return q_; }
  const Vec2& qd() const { return qd_; }
  const ArmParams& params() const { return arm_; }
  double energy() const { return arm_energy(arm_, q_, qd_); }

 private:
  ArmParams arm_;
  ArmTerms terms_ = {};  // arm_terms(arm_)
  double tau_max_[2] = {0.0, 0.0};
  double T_ = 0.0, t0_ = 0.0, h_ = 0.0;
  int substeps_ = 0;
  std::int64_t k_ = 0;
  Vec2 q_ = Vec2::Zero(), qd_ = Vec2::Zero(), q0_ = Vec2::Zero(), qd0_ = Vec2::Zero();
};

}  // namespace lqtrack

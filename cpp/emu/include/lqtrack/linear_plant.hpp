// Emulated linear plant: J decoupled LTI axes x' = A x + B u, y = D x (10)-(11), each advanced
// exactly over one controller period with the ZOH transition matrices Ad = e^{AT},
// Bd = int_0^T e^{As} ds B, computed once in configure(). The hydraulic joint (7)-(9), the single
// integrator (39) and the double integrator (3)-(4) are factories for one axis.
#pragma once

#include <cstdint>

#include "lqtrack/plant.hpp"
#include "lqtrack/status.hpp"
#include "lqtrack/types.hpp"

namespace lqtrack {

// What the plant's sensors deliver (and so what the I/O card samples): the outputs D x of every
// axis (P-feedback laws) or every state of every axis (state-feedback laws), axis-major.
enum class SenseMode : std::uint8_t { kOutputs = 0, kState = 1 };

// One axis, row-major plain arrays: A[i][j] is row i, column j. Unused entries are ignored.
struct LtiAxisParams {
  int n = 0;  // states, 1..kMaxStates
  int m = 1;  // inputs, 1..kMaxInputs
  int p = 1;  // outputs, 1..kMaxOutputs
  double A[kMaxStates][kMaxStates] = {};
  double B[kMaxStates][kMaxInputs] = {};
  double D[kMaxOutputs][kMaxStates] = {};
  double x0[kMaxStates] = {};  // initial state
};

// Single integrator z1' = K v (39): n = m = p = 1.
LtiAxisParams single_integrator_axis(double K = 1.0);
// Double integrator x1' = x2, x2' = u (3)-(4): n = 2, m = p = 1, y = x1.
LtiAxisParams double_integrator_axis();
// Hydraulic joint (7)-(9): z = (q, q', q''), z3' = -omega_h^2 z2 - 2 zeta omega_h z3
// + K omega_h^2 v; n = 3, m = p = 1, y = z1.
LtiAxisParams hydraulic_axis(double omega_h, double zeta, double K);

struct LinearPlantParams {
  int axes = 1;                       // J, 1..kMaxAxes
  LtiAxisParams axis[kMaxAxes] = {};  // axis[0..axes): all with the same n, m, p
  double T = 0.01;                    // controller period, s
  double t0 = 0.0;                    // time of step 0, s
  SenseMode sense = SenseMode::kOutputs;
};

// `axes` copies of one axis (J identical axes).
LinearPlantParams uniform_linear_params(const LtiAxisParams& axis, int axes, double T,
                                        double t0 = 0.0);

class LinearPlant : public Plant {
 public:
  // Validates (dimensions, finiteness, T > 0) and computes Ad, Bd per axis. On failure the
  // plant is left unconfigured (inputs() == 0). `prefix` names the keys in messages.
  Status configure(const LinearPlantParams& p, Error& err, const char* prefix = "plant.linear");

  int inputs() const override { return axes_ * m_; }
  int sensors() const override { return axes_ * (sense_ == SenseMode::kState ? n_ : p_); }
  int outputs() const override { return axes_ * p_; }
  // x <- Ad x + Bd u per axis; u is axis-major (axes * m values).
  void step(const double* u) override;
  void sense(double* y) const override;
  void true_outputs(double* y) const override;  // D x per axis (formed at most once a step)
  double time() const override { return t0_ + static_cast<double>(k_) * T_; }

  void reset();  // back to x0 and step 0
  std::int64_t steps() const { return k_; }
  int axes() const { return axes_; }
  int states() const { return n_; }
  const double* state(int axis) const { return x_[axis]; }
  // ZOH matrices of an axis, row-major: Ad n x n (stride kMaxStates), Bd n x m (stride kMaxInputs).
  const double (*Ad(int axis) const)[kMaxStates] { return Ad_[axis]; }
  const double (*Bd(int axis) const)[kMaxInputs] { return Bd_[axis]; }

 private:
  int axes_ = 0, n_ = 0, m_ = 0, p_ = 0;
  SenseMode sense_ = SenseMode::kOutputs;
  double T_ = 0.0, t0_ = 0.0;
  std::int64_t k_ = 0;
  double Ad_[kMaxAxes][kMaxStates][kMaxStates] = {};
  double Bd_[kMaxAxes][kMaxStates][kMaxInputs] = {};
  double D_[kMaxAxes][kMaxOutputs][kMaxStates] = {};
  double x_[kMaxAxes][kMaxStates] = {};
  double x0_[kMaxAxes][kMaxStates] = {};
  // D x per axis, axis-major, formed on the first read after x changes: a HIL tick reads it
  // twice (the card's sample and the logged true output), a plant stepped alone never.
  const double* output_values() const;
  mutable double y_[kMaxAxes * kMaxOutputs] = {};
  mutable bool y_valid_ = false;
};

}  // namespace lqtrack

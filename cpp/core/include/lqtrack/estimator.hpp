// The steady-state Kalman filter of laws 8 and 9 (docs/method.md, "The 1 kHz estimator"): per
// axis, at every card sample (period est_period of the table),
//   correct:  xhat = xbar + L (y - C xbar)         (skipped for a stale or invalid sample)
//   predict:  xbar' = Phi xhat + Gamma u            (u: what was written to the D/A)
// with Phi, Gamma, C and L computed off-line and stored in the table (est_model, est_gain).
// Configured once from a loaded Table; correct() and predict() never allocate, throw or do I/O.
#pragma once

#include "lqtrack/status.hpp"
#include "lqtrack/table.hpp"
#include "lqtrack/types.hpp"

namespace lqtrack {

class Estimator {
 public:
  // Copies the table's model and gain (a few dozen numbers per axis) into fixed-size storage.
  Status configure(const Table& table, Error& err);
  bool configured() const { return J_ > 0; }
  // Back to "no sample yet": the first usable sample starts the estimate at C^+ y, at rest.
  void reset();

  // y: J*p measured outputs of this card sample; usable false for a stale or invalid sample.
  void correct(const double* y, bool usable);
  // u: J*m outputs held over the next card period.
  void predict(const double* u);

  int axes() const { return J_; }
  int states() const { return n_; }
  double period() const { return Te_; }
  int steps() const { return steps_; }
  bool started() const { return started_; }
  const double* state() const { return xhat_; }    // J*n, axis-major: the corrected estimate
  const double* output() const { return yhat_; }   // J*p: C xhat
  std::int64_t samples() const { return samples_; }  // card samples corrected so far

 private:
  int J_ = 0, n_ = 0, m_ = 0, p_ = 0, steps_ = 0;
  double Te_ = 0.0;
  bool started_ = false;
  std::int64_t samples_ = 0;
  StateMat Phi_[kMaxAxes];
  InputMat Gamma_[kMaxAxes];
  MatN<kMaxOutputs, kMaxStates> C_[kMaxAxes];
  MatN<kMaxStates, kMaxOutputs> L_[kMaxAxes], Cpinv_[kMaxAxes];
  StateVec xbar_[kMaxAxes];  // the prediction for the next sample
  double xhat_[kMaxAxes * kMaxStates] = {};
  double yhat_[kMaxAxes * kMaxOutputs] = {};
};

}  // namespace lqtrack

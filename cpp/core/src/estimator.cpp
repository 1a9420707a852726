#include "lqtrack/estimator.hpp"

#include <Eigen/QR>

namespace lqtrack {

Status Estimator::configure(const Table& table, Error& err) {
  J_ = 0;
  if (!table.loaded() || !table.has_estimator()) {
    return err.set(Status::kTableMissingSection, "estimator: table has no est_model, est_gain, est_period");
  }
  const int J = table.axes(), n = table.states(), m = table.inputs(), p = table.outputs();
  const TableRow M = table.est_model(), Lg = table.est_gain();
  const int w = n + m;  // columns of one [[Phi, Gamma], [C, 0]] block
  for (int j = 0; j < J; ++j) {
    const TableRow Mj = M + j * (n + p) * w;
    const TableRow Lj = Lg + j * n * p;
    Phi_[j].resize(n, n);
    Gamma_[j].resize(n, m);
    C_[j].resize(p, n);
    L_[j].resize(n, p);
    for (int r = 0; r < n; ++r) {
      for (int c = 0; c < n; ++c) Phi_[j](r, c) = Mj[r * w + c];
      for (int c = 0; c < m; ++c) Gamma_[j](r, c) = Mj[r * w + n + c];
      for (int c = 0; c < p; ++c) L_[j](r, c) = Lj[r * p + c];
    }
    for (int r = 0; r < p; ++r) {
      for (int c = 0; c < n; ++c) C_[j](r, c) = Mj[(n + r) * w + c];
    }
    const Eigen::MatrixXd Cd = C_[j];
    const Eigen::MatrixXd pinv = Cd.completeOrthogonalDecomposition().pseudoInverse();
    Cpinv_[j] = pinv;
  }
  J_ = J, n_ = n, m_ = m, p_ = p;
  Te_ = table.est_period();
  steps_ = table.est_steps();
  reset();
  return Status::kOk;
}

void Estimator::reset() {
  started_ = false;
  samples_ = 0;
  for (int j = 0; j < J_; ++j) xbar_[j].setZero(n_);
  for (double& v : xhat_) v = 0.0;
  for (double& v : yhat_) v = 0.0;
}

void Estimator::correct(const double* y, bool usable) {
  for (int j = 0; j < J_; ++j) {
    StateVec x = xbar_[j];
    if (usable) {
      VecN<kMaxOutputs> yj(p_);
      for (int i = 0; i < p_; ++i) yj(i) = y[j * p_ + i];
      if (started_) {
        x += L_[j] * (yj - C_[j] * x);
      } else {
        x = Cpinv_[j] * yj;  // the axis starts at rest: the first sample gives its position
      }
    }
    for (int c = 0; c < n_; ++c) xhat_[j * n_ + c] = x(c);
    const VecN<kMaxOutputs> yh = C_[j] * x;
    for (int i = 0; i < p_; ++i) yhat_[j * p_ + i] = yh(i);
  }
  if (usable) {
    started_ = true;
    ++samples_;
  }
}

void Estimator::predict(const double* u) {
  if (!started_) return;  // nothing to propagate before the first sample
  for (int j = 0; j < J_; ++j) {
    StateVec x(n_);
    for (int c = 0; c < n_; ++c) x(c) = xhat_[j * n_ + c];
    VecN<kMaxInputs> uj(m_);
    for (int a = 0; a < m_; ++a) uj(a) = u[j * m_ + a];
    xbar_[j].noalias() = Phi_[j] * x + Gamma_[j] * uj;
  }
}

}  // namespace lqtrack

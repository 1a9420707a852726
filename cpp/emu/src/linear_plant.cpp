#include "lqtrack/linear_plant.hpp"

#include <cmath>

#include "lqtrack/zoh.hpp"

namespace lqtrack {

LtiAxisParams single_integrator_axis(double K) {
  LtiAxisParams a;
  a.n = 1;
  a.B[0][0] = K;
  a.D[0][0] = 1.0;
  return a;
}

LtiAxisParams double_integrator_axis() {
  LtiAxisParams a;
  a.n = 2;
  a.A[0][1] = 1.0;
  a.B[1][0] = 1.0;
  a.D[0][0] = 1.0;
  return a;
}

LtiAxisParams hydraulic_axis(double omega_h, double zeta, double K) {
  LtiAxisParams a;
  a.n = 3;
  a.A[0][1] = 1.0;
  a.A[1][2] = 1.0;
  a.A[2][1] = -omega_h * omega_h;
  a.A[2][2] = -2.0 * zeta * omega_h;
  a.B[2][0] = K * omega_h * omega_h;
  a.D[0][0] = 1.0;
  return a;
}

LinearPlantParams uniform_linear_params(const LtiAxisParams& axis, int axes, double T, double t0) {
  LinearPlantParams p;
  p.axes = axes;
  for (int j = 0; j < kMaxAxes; ++j) p.axis[j] = axis;
  p.T = T;
  p.t0 = t0;
  return p;
}

namespace {

bool all_finite(const double* v, int count) {
  for (int i = 0; i < count; ++i) {
    if (!std::isfinite(v[i])) return false;
  }
  return true;
}

}  // namespace

Status LinearPlant::configure(const LinearPlantParams& p, Error& err, const char* prefix) {
  axes_ = 0;  // unconfigured until everything has been checked
  if (p.axes < 1 || p.axes > kMaxAxes) {
    return err.set(Status::kConfigRange, "%s.axes = %d, expected 1..%d", prefix, p.axes, kMaxAxes);
  }
  if (!(p.T > 0.0) || !std::isfinite(p.T)) {
    return err.set(Status::kConfigRange, "%s.T = %.15g, expected a finite period > 0", prefix, p.T);
  }
  if (!std::isfinite(p.t0)) {
    return err.set(Status::kConfigRange, "%s.t0 = %.15g, expected a finite time", prefix, p.t0);
  }
  if (p.sense != SenseMode::kOutputs && p.sense != SenseMode::kState) {
    return err.set(Status::kConfigRange, "%s.sense = %d, expected outputs or state", prefix,
                   static_cast<int>(p.sense));
  }
  const LtiAxisParams& a0 = p.axis[0];
  for (int j = 0; j < p.axes; ++j) {
    const LtiAxisParams& a = p.axis[j];
    if (a.n < 1 || a.n > kMaxStates) {
      return err.set(Status::kConfigRange, "%s.axis[%d].n = %d, expected 1..%d", prefix, j, a.n, kMaxStates);
    }
    if (a.m < 1 || a.m > kMaxInputs) {
      return err.set(Status::kConfigRange, "%s.axis[%d].m = %d, expected 1..%d", prefix, j, a.m, kMaxInputs);
    }
    if (a.p < 1 || a.p > kMaxOutputs) {
      return err.set(Status::kConfigRange, "%s.axis[%d].p = %d, expected 1..%d", prefix, j, a.p, kMaxOutputs);
    }
    if (a.n != a0.n || a.m != a0.m || a.p != a0.p) {
      return err.set(Status::kConfigRange,
                     "%s.axis[%d]: n, m, p = %d, %d, %d, expected those of axis 0 (%d, %d, %d)", prefix, j,
                     a.n, a.m, a.p, a0.n, a0.m, a0.p);
    }
    if (!all_finite(&a.A[0][0], kMaxStates * kMaxStates)) {
      return err.set(Status::kConfigRange, "%s.axis[%d].A holds a non-finite value", prefix, j);
    }
    if (!all_finite(&a.B[0][0], kMaxStates * kMaxInputs)) {
      return err.set(Status::kConfigRange, "%s.axis[%d].B holds a non-finite value", prefix, j);
    }
    if (!all_finite(&a.D[0][0], kMaxOutputs * kMaxStates)) {
      return err.set(Status::kConfigRange, "%s.axis[%d].D holds a non-finite value", prefix, j);
    }
    if (!all_finite(a.x0, kMaxStates)) {
      return err.set(Status::kConfigRange, "%s.axis[%d].x0 holds a non-finite value", prefix, j);
    }
  }
  const int n = a0.n, m = a0.m, pp = a0.p;
  for (int j = 0; j < p.axes; ++j) {
    const LtiAxisParams& a = p.axis[j];
    StateMat A(n, n), Ad;
    InputMat B(n, m), Bd;
    for (int r = 0; r < n; ++r) {
      for (int c = 0; c < n; ++c) A(r, c) = a.A[r][c];
      for (int c = 0; c < m; ++c) B(r, c) = a.B[r][c];
    }
    // A T, B T finite first (the exponential of an infinite matrix has no answer), then the ZOH
    // matrices the plant steps with: a non-finite one would put NaN into every state.
    if (!(A * p.T).allFinite() || !(B * p.T).allFinite() ||
        zoh_discretize(A, B, p.T, Ad, Bd, err) != Status::kOk || !Ad.allFinite() || !Bd.allFinite()) {
      return err.set(Status::kConfigRange, "%s.axis[%d]: the ZOH matrices Ad, Bd over T = %.15g are not finite",
                     prefix, j, p.T);
    }
    for (int r = 0; r < kMaxStates; ++r) {
      for (int c = 0; c < kMaxStates; ++c) Ad_[j][r][c] = (r < n && c < n) ? Ad(r, c) : 0.0;
      for (int c = 0; c < kMaxInputs; ++c) Bd_[j][r][c] = (r < n && c < m) ? Bd(r, c) : 0.0;
      x0_[j][r] = r < n ? a.x0[r] : 0.0;
    }
    for (int r = 0; r < kMaxOutputs; ++r) {
      for (int c = 0; c < kMaxStates; ++c) D_[j][r][c] = (r < pp && c < n) ? a.D[r][c] : 0.0;
    }
  }
  n_ = n;
  m_ = m;
  p_ = pp;
  sense_ = p.sense;
  T_ = p.T;
  t0_ = p.t0;
  axes_ = p.axes;
  reset();
  return Status::kOk;
}

namespace {

template <int N>
double dot_fixed(const double (&d)[kMaxStates], const double (&x)[kMaxStates]) {
  double acc = 0.0;
  for (int c = 0; c < N; ++c) acc += d[c] * x[c];
  return acc;
}

// y = D x per axis into y (axis-major).
void form_outputs(const double (&D)[kMaxAxes][kMaxOutputs][kMaxStates],
                  const double (&x)[kMaxAxes][kMaxStates], int axes, int n, int p, double* y) {
  for (int j = 0; j < axes; ++j) {
    if (p == 1 && n <= 3) {  // one output of a small axis (every paper plant): fixed size
      y[j] = n == 3 ? dot_fixed<3>(D[j][0], x[j]) : n == 2 ? dot_fixed<2>(D[j][0], x[j])
                                                          : dot_fixed<1>(D[j][0], x[j]);
      continue;
    }
    for (int r = 0; r < p; ++r) {
      double acc = 0.0;
      for (int c = 0; c < n; ++c) acc += D[j][r][c] * x[j][c];
      y[j * p + r] = acc;
    }
  }
}

}  // namespace

void LinearPlant::reset() {
  k_ = 0;
  for (int j = 0; j < kMaxAxes; ++j) {
    for (int i = 0; i < kMaxStates; ++i) x_[j][i] = x0_[j][i];
  }
  y_valid_ = false;
}

namespace {

// One axis x <- Ad x + Bd u with the sizes known at compile time (the common small axes): the
// rows are independent chains the compiler can interleave, and locals rule out aliasing.
template <int N, int M>
void step_fixed(const double (&Ad)[kMaxStates][kMaxStates], const double (&Bd)[kMaxStates][kMaxInputs],
                double (&x)[kMaxStates], const double* u) {
  double xs[N], us[M], next[N];
  for (int c = 0; c < N; ++c) xs[c] = x[c];
  for (int c = 0; c < M; ++c) us[c] = u[c];
  for (int r = 0; r < N; ++r) {
    double acc = 0.0;
    for (int c = 0; c < N; ++c) acc += Ad[r][c] * xs[c];
    for (int c = 0; c < M; ++c) acc += Bd[r][c] * us[c];
    next[r] = acc;
  }
  for (int r = 0; r < N; ++r) x[r] = next[r];
}

void step_any(const double (&Ad)[kMaxStates][kMaxStates], const double (&Bd)[kMaxStates][kMaxInputs],
              double (&x)[kMaxStates], const double* u, int n, int m) {
  double next[kMaxStates];
  for (int r = 0; r < n; ++r) {
    double acc = 0.0;
    for (int c = 0; c < n; ++c) acc += Ad[r][c] * x[c];
    for (int c = 0; c < m; ++c) acc += Bd[r][c] * u[c];
    next[r] = acc;
  }
  for (int r = 0; r < n; ++r) x[r] = next[r];
}

}  // namespace

void LinearPlant::step(const double* u) {
  // The same arithmetic in the same order on every path, so results do not depend on the path.
  for (int j = 0; j < axes_; ++j) {
    const double* uj = u + j * m_;
    if (m_ == 1 && n_ == 1) step_fixed<1, 1>(Ad_[j], Bd_[j], x_[j], uj);
    else if (m_ == 1 && n_ == 2) step_fixed<2, 1>(Ad_[j], Bd_[j], x_[j], uj);
    else if (m_ == 1 && n_ == 3) step_fixed<3, 1>(Ad_[j], Bd_[j], x_[j], uj);
    else step_any(Ad_[j], Bd_[j], x_[j], uj, n_, m_);
  }
  ++k_;
  y_valid_ = false;
}

const double* LinearPlant::output_values() const {
  if (!y_valid_) {
    form_outputs(D_, x_, axes_, n_, p_, y_);
    y_valid_ = true;
  }
  return y_;
}

void LinearPlant::true_outputs(double* y) const {
  const double* out = output_values();
  for (int i = 0; i < axes_ * p_; ++i) y[i] = out[i];
}

void LinearPlant::sense(double* y) const {
  if (sense_ == SenseMode::kOutputs) {
    const double* out = output_values();
    for (int i = 0; i < axes_ * p_; ++i) y[i] = out[i];
    return;
  }
  for (int j = 0; j < axes_; ++j) {
    for (int i = 0; i < n_; ++i) y[j * n_ + i] = x_[j][i];
  }
}

}  // namespace lqtrack

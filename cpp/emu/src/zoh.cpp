#include "lqtrack/zoh.hpp"

#include <cmath>
#include <unsupported/Eigen/MatrixFunctions>

namespace lqtrack {

Status zoh_discretize(const StateMat& A, const InputMat& B, double T, StateMat& Ad, InputMat& Bd,
                      Error& err) {
  const Eigen::Index n = A.rows(), m = B.cols();
  if (A.cols() != n || B.rows() != n || n == 0) {
    return err.set(Status::kConfigRange, "zoh: A is %ldx%ld and B is %ldx%ld, expected A n-by-n and B n-by-m",
                   static_cast<long>(A.rows()), static_cast<long>(A.cols()),
                   static_cast<long>(B.rows()), static_cast<long>(B.cols()));
  }
  if (!(T > 0.0) || !std::isfinite(T)) {
    return err.set(Status::kConfigRange, "zoh: period T = %g, expected a finite T > 0", T);
  }
  Eigen::MatrixXd M = Eigen::MatrixXd::Zero(n + m, n + m);
  M.topLeftCorner(n, n) = A * T;
  M.topRightCorner(n, m) = B * T;
  const Eigen::MatrixXd E = M.exp();
  if (!E.allFinite()) {
    return err.set(Status::kConfigRange, "zoh: e^{AT} is not finite for T = %g", T);
  }
  Ad = E.topLeftCorner(n, n);
  Bd = E.topRightCorner(n, m);
  return Status::kOk;
}

}  // namespace lqtrack

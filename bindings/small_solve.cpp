// Small dense algebra of the off-line solver (lqtrack.solution.doubling): the algebraic
// Riccati, Lyapunov and Stein equations of every axis by doubling, and the closed-form terminal
// correction of the finite horizon. The same iterations as the numpy formulation they replace,
// one axis after another in Eigen: on (2, 2) matrices numpy's per-call overhead was the whole
// cost (issue 16 §4, short problems). Arrays are C-contiguous (J, a, b) stacks; a function
// returns None where the method gives no answer, and the Python caller then falls back.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

namespace py = pybind11;

namespace lqtrack::bindings {
namespace {

// Matrices of at most kSmall rows and columns live on the stack (no allocation per product);
// larger axes use heap-sized ones. Every algorithm below is a template over the two.
constexpr int kSmall = 8;
using SmallMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kSmall, kSmall>;
using BigMat = Eigen::MatrixXd;
using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using Array = py::array_t<double, py::array::c_style | py::array::forcecast>;

constexpr int kMaxIter = 64;      // A_k ~ Ac^(2^k): reaches a spectral radius of 1 - 1e-18
constexpr double kResidual = 1e-11;  // relative residual the answer must meet

// A (J, a, b) stack, checked.
struct Stack {
  Array arr;
  py::ssize_t J, a, b;
  Stack(const Array& x, const char* name) : arr(x) {
    if (arr.ndim() != 3) throw std::invalid_argument(std::string(name) + ": expected (J, a, b)");
    J = arr.shape(0);
    a = arr.shape(1);
    b = arr.shape(2);
  }
  template <class Mat>
  Mat at(py::ssize_t j) const {
    return Eigen::Map<const RowMat>(arr.data() + j * a * b, a, b);
  }
};

void need(bool ok, const char* what) {
  if (!ok) throw std::invalid_argument(std::string("small_solve: ") + what);
}

template <class D>
typename D::PlainObject sym(const Eigen::MatrixBase<D>& X) {
  return 0.5 * (X + X.transpose());
}

template <class D>
double maxabs(const Eigen::MatrixBase<D>& X) {
  return X.size() ? X.cwiseAbs().maxCoeff() : 0.0;
}

// |res| within kResidual of the largest of the equation's terms.
template <class Mat>
bool small(const Mat& res, std::initializer_list<const Mat*> terms) {
  double scale = 0.0;
  for (const Mat* t : terms) scale = std::max(scale, maxabs(*t));
  return maxabs(res) <= kResidual * std::max(scale, 1e-300);
}

// M^-1 rhs by LU with partial pivoting (LAPACK's gesv, as numpy.linalg.solve).
template <class Mat, class D>
Mat solve(const Mat& M, const Eigen::MatrixBase<D>& rhs) {
  return M.partialPivLu().solve(rhs);
}

template <class Mat>
Mat inverse(const Mat& M) {
  return M.partialPivLu().solve(Mat::Identity(M.rows(), M.cols()));
}

// Structure-preserving doubling from (A_0, G_0, H_0) to the fixed point H of
// H_{k+1} = H_k + A_k^T H_k (I + G_k H_k)^-1 A_k; false if it does not get there.
template <class Mat>
bool doubled(Mat A, Mat G, Mat H, Mat& X) {
  using Wide = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, Mat::MaxRowsAtCompileTime,
                             Mat::MaxColsAtCompileTime == Eigen::Dynamic
                                 ? Eigen::Dynamic
                                 : 2 * Mat::MaxColsAtCompileTime>;
  const Eigen::Index n = A.rows();
  const Mat eye = Mat::Identity(n, n);
  Wide AG(n, 2 * n);
  for (int it = 0; it < kMaxIter; ++it) {
    const Mat W = eye + G * H;
    AG << A, G;
    const Wide V = W.partialPivLu().solve(AG);
    const Mat V1 = V.leftCols(n), V2 = V.rightCols(n);
    const Mat At = A.transpose();
    const Mat H_new = H + At * H * V1;
    G = G + A * V2 * At;
    A = A * V1;
    if (!H_new.allFinite()) return false;
    const double change = maxabs(H_new - H);
    H = sym(H_new);
    if (change <= 1e-15 * maxabs(H)) {
      X = H;
      return true;
    }
  }
  return false;
}

// L = A L A^T + S by doubling the series sum A^k S (A^T)^k.
template <class Mat>
bool series(const Mat& A, const Mat& S, Mat& out) {
  Mat L = S, P = A;
  for (int it = 0; it < kMaxIter; ++it) {
    const Mat inc = P * L * P.transpose();
    L = L + inc;
    if (!L.allFinite()) return false;
    if (maxabs(inc) <= 1e-17 * maxabs(L)) {
      out = sym(L);
      return true;
    }
    P = P * P;
  }
  return false;
}

template <class Mat>
bool care_axis(const Mat& A, const Mat& B, const Mat& Q, const Mat& R, Mat& X) {
  const Eigen::Index n = A.rows();
  const Mat eye = Mat::Identity(n, n);
  const Mat G = sym(B * solve(R, B.transpose()));
  const Mat H = sym(Q);
  // the Cayley shift: about the closed loop's speed and beyond A's own eigenvalues
  double gam = std::max(2.0 * A.norm(), std::sqrt(std::sqrt(G.norm() * H.norm())));
  if (!(gam > 0.0)) gam = 1.0;
  const Mat Ag = A - gam * eye;
  const Mat AgiG = solve(Ag, G);
  const Mat Wg = Ag.transpose() + H * AgiG;
  const Mat Vg = Wg.transpose();
  const Mat A0 = eye + 2.0 * gam * inverse(Vg);
  const Mat G0 = 2.0 * gam * solve(Vg, AgiG.transpose()).transpose();
  const Mat H0 = 2.0 * gam * solve(Wg, H * inverse(Ag));
  if (!(A0.allFinite() && G0.allFinite() && H0.allFinite())) return false;
  if (!doubled(A0, sym(G0), sym(H0), X)) return false;
  const Mat Ac = A - G * X;
  const Eigen::VectorXcd lam = Ac.eigenvalues();
  for (Eigen::Index i = 0; i < lam.size(); ++i) {
    if (!(lam[i].real() < 0.0)) return false;
  }
  const Mat XA = X * A, XGX = X * G * X;
  const Mat res = A.transpose() * X + XA - XGX + H;
  return small(res, {&XA, &Q, &XGX});
}

template <class Mat>
bool dare_axis(const Mat& A, const Mat& B, const Mat& Q, const Mat& R, Mat& X) {
  const Mat G = B * solve(R, B.transpose());
  if (!doubled(A, sym(G), sym(Q), X)) return false;
  const Mat Bt = B.transpose();
  const Mat K = solve(Mat(R + Bt * X * B), Bt * X * A);
  const Mat Ac = A - B * K;
  const Eigen::VectorXcd lam = Ac.eigenvalues();
  for (Eigen::Index i = 0; i < lam.size(); ++i) {
    if (!(std::abs(lam[i]) < 1.0)) return false;
  }
  const Mat res = A.transpose() * X * Ac - X + Q;
  return small(res, {&X, &Q});
}

template <class Mat>
bool lyapunov_axis(const Mat& Ac, const Mat& S, Mat& W) {
  const Eigen::Index n = Ac.rows();
  const Mat eye = Mat::Identity(n, n);
  double gam = Ac.norm();
  if (!(gam > 0.0)) gam = 1.0;
  const Mat U = inverse(Mat(Ac - gam * eye));
  if (!U.allFinite()) return false;
  if (!series(Mat(U * (Ac + gam * eye)), Mat(2.0 * gam * U * S * U.transpose()), W)) return false;
  const Mat AW = Ac * W;
  const Mat res = AW + W * Ac.transpose() + S;
  return small(res, {&AW, &S});
}

template <class Mat>
void put(double* out, const Mat& X) {
  Eigen::Map<RowMat>(out, X.rows(), X.cols()) = X;
}

// Runs ok = f(j, X) for every axis j; the (J, n, n) stack of X, or None if any axis fails.
template <class Mat, class F>
py::object per_axis(py::ssize_t J, py::ssize_t n, F f) {
  Array out({J, n, n});
  Mat X;
  for (py::ssize_t j = 0; j < J; ++j) {
    if (!f(j, X)) return py::none();
    put(out.mutable_data() + j * n * n, X);
  }
  return std::move(out);
}

bool fits(py::ssize_t a, py::ssize_t b) { return a <= kSmall && b <= kSmall; }

template <class Mat, bool continuous>
py::object riccati(const Stack& A, const Stack& B, const Stack& Q, const Stack& R) {
  return per_axis<Mat>(A.J, A.a, [&](py::ssize_t j, Mat& X) {
    const Mat a = A.at<Mat>(j), b = B.at<Mat>(j), q = Q.at<Mat>(j), r = R.at<Mat>(j);
    return continuous ? care_axis(a, b, q, r, X) : dare_axis(a, b, q, r, X);
  });
}

template <bool continuous>
py::object are(const Array& a, const Array& b, const Array& q, const Array& r) {
  const Stack A(a, "A"), B(b, "B"), Q(q, "Q"), R(r, "R");
  need(A.a == A.b && B.J == A.J && B.a == A.a && Q.J == A.J && Q.a == A.a && Q.b == A.a &&
           R.J == A.J && R.a == B.b && R.b == B.b,
       "A (J, n, n), B (J, n, m), Q (J, n, n), R (J, m, m)");
  return fits(A.a, B.b) ? riccati<SmallMat, continuous>(A, B, Q, R)
                        : riccati<BigMat, continuous>(A, B, Q, R);
}

template <class Mat, bool lyap>
py::object stein_like(const Stack& A, const Stack& S) {
  return per_axis<Mat>(A.J, A.a, [&](py::ssize_t j, Mat& X) {
    const Mat a = A.at<Mat>(j), s = S.at<Mat>(j);
    return lyap ? lyapunov_axis(a, s, X) : series(a, s, X);
  });
}

template <bool lyap>
py::object stein_or_lyapunov(const Array& a, const Array& s) {
  const Stack A(a, "A"), S(s, "S");
  need(A.a == A.b && S.J == A.J && S.a == A.a && S.b == A.a, "A, S (J, n, n)");
  return fits(A.a, A.a) ? stein_like<SmallMat, lyap>(A, S) : stein_like<BigMat, lyap>(A, S);
}

// R_inf + X_i, X_i = (Phi^T)^i X0 (I + W_i X0)^-1 Phi^i, W_i = W_inf - Phi^i W_inf (Phi^T)^i,
// i = 0..L, the window doubled up to L_max until every axis has converged (|X_i| within
// `converged` of |R_inf|) within it (lqtrack.solution.continuous.terminal_correction).
template <class Mat>
py::object correction(const Stack& Phi, const Stack& Winf, const Stack& X0, const Stack& Rinf,
                      py::ssize_t L, py::ssize_t L_max, double converged) {
  const py::ssize_t J = Phi.J, n = Phi.a;
  std::vector<Mat> phi(J), winf(J), x0(J), rinf(J);
  std::vector<double> scale(J);
  for (py::ssize_t j = 0; j < J; ++j) {
    phi[j] = Phi.at<Mat>(j);
    winf[j] = Winf.at<Mat>(j);
    x0[j] = X0.at<Mat>(j);
    rinf[j] = Rinf.at<Mat>(j);
    scale[j] = maxabs(rinf[j]);
  }
  const Mat eye = Mat::Identity(n, n);
  std::vector<Mat> E;  // Phi^0..Phi^L of one axis, by doubling: Phi^(k + 2^d) = Phi^k Phi^(2^d)
  std::vector<py::ssize_t> last_big(J);
  Array R;
  while (true) {
    R = Array({L + 1, J, n, n});
    double* out = R.mutable_data();
    for (py::ssize_t j = 0; j < J; ++j) {
      E.assign(1, eye);
      E.reserve(L + 1);
      Mat top = phi[j];
      const std::size_t want = static_cast<std::size_t>(L) + 1;
      while (E.size() < want) {
        const std::size_t len = E.size();
        for (std::size_t k = 0; k < len && E.size() < want; ++k) E.push_back(E[k] * top);
        top = top * top;
      }
      last_big[j] = -1;
      for (py::ssize_t i = 0; i <= L; ++i) {
        const Mat& Ei = E[i];
        const Mat W = winf[j] - Ei * winf[j] * Ei.transpose();
        const Mat Z = solve(Mat(eye + W * x0[j]), Ei);
        const Mat X = Ei.transpose() * x0[j] * Z;
        put(out + (i * J + j) * n * n, Mat(rinf[j] + sym(X)));
        if (!(maxabs(X) <= converged * scale[j])) last_big[j] = i;
      }
    }
    bool all_in = true;
    for (py::ssize_t j = 0; j < J; ++j) all_in = all_in && last_big[j] < L;
    if (all_in || L == L_max) break;
    L = std::min(L_max, 2 * L);
  }
  const double* r = R.data();
  for (py::ssize_t k = 0; k < R.size(); ++k) {
    if (!std::isfinite(r[k])) return py::none();
  }
  py::array_t<py::ssize_t> i_conv(J);
  for (py::ssize_t j = 0; j < J; ++j) {
    i_conv.mutable_at(j) = last_big[j] < L ? last_big[j] + 1 : -1;
  }
  return py::make_tuple(R, i_conv);
}

py::object terminal_correction(const Array& phi, const Array& w_inf, const Array& x0,
                               const Array& r_inf, py::ssize_t L, py::ssize_t L_max,
                               double converged) {
  const Stack Phi(phi, "Phi"), Winf(w_inf, "W_inf"), X0(x0, "X0"), Rinf(r_inf, "R_inf");
  for (const Stack* s : {&Phi, &Winf, &X0, &Rinf}) {
    need(s->J == Phi.J && s->a == Phi.a && s->b == Phi.a, "terminal_correction: (J, n, n)");
  }
  need(L >= 0 && L <= L_max, "terminal_correction: 0 <= L <= L_max");
  return fits(Phi.a, Phi.a) ? correction<SmallMat>(Phi, Winf, X0, Rinf, L, L_max, converged)
                            : correction<BigMat>(Phi, Winf, X0, Rinf, L, L_max, converged);
}

// X_i = A_i^-1 B_i for stacks A (..., n, n), B (..., n, k): numpy.linalg.solve without its
// per-matrix dispatch, which dominated on thousands of (2, 2) systems.
template <class Mat>
void solve_each(const double* a, const double* b, double* x, py::ssize_t K, py::ssize_t n,
                py::ssize_t k) {
  for (py::ssize_t i = 0; i < K; ++i) {
    const Mat Ai = Eigen::Map<const RowMat>(a + i * n * n, n, n);
    const Mat Bi = Eigen::Map<const RowMat>(b + i * n * k, n, k);
    put(x + i * n * k, Mat(Ai.partialPivLu().solve(Bi)));
  }
}

Array solve_stack(const Array& a, const Array& b) {
  need(a.ndim() >= 2 && b.ndim() == a.ndim() && a.shape(a.ndim() - 1) == a.shape(a.ndim() - 2) &&
           b.shape(b.ndim() - 2) == a.shape(a.ndim() - 1),
       "solve_stack: A (..., n, n), B (..., n, k)");
  const py::ssize_t d = a.ndim(), n = a.shape(d - 1), k = b.shape(d - 1);
  py::ssize_t K = 1;
  for (py::ssize_t i = 0; i < d - 2; ++i) {
    need(a.shape(i) == b.shape(i), "solve_stack: A and B stacked alike");
    K *= a.shape(i);
  }
  std::vector<py::ssize_t> shape(b.shape(), b.shape() + d);
  Array x(shape);
  if (fits(n, k)) {
    solve_each<SmallMat>(a.data(), b.data(), x.mutable_data(), K, n, k);
  } else {
    solve_each<BigMat>(a.data(), b.data(), x.mutable_data(), K, n, k);
  }
  return x;
}

}  // namespace

void bind_small_solve(py::module_& m) {
  m.def("small_care", &are<true>, py::arg("A"), py::arg("B"), py::arg("Q"), py::arg("R"),
        "Stabilizing X of A^T X + X A - X B R^-1 B^T X + Q = 0 per axis by the Cayley transform "
        "and doubling, stable closed loop and residual checked; None where it gives none.");
  m.def("small_dare", &are<false>, py::arg("A"), py::arg("B"), py::arg("Q"), py::arg("R"),
        "Stabilizing X of the discrete ARE per axis by doubling, checked as small_care.");
  m.def("small_stein", &stein_or_lyapunov<false>, py::arg("A"), py::arg("S"),
        "L = A L A^T + S per axis by doubling the series; None if it does not converge.");
  m.def("small_lyapunov", &stein_or_lyapunov<true>, py::arg("Ac"), py::arg("S"),
        "W of Ac W + W Ac^T + S = 0 per axis (Cayley transform, then small_stein), residual "
        "checked; None if that fails.");
  m.def("small_terminal_correction", &terminal_correction, py::arg("Phi"), py::arg("W_inf"),
        py::arg("X0"), py::arg("R_inf"), py::arg("L"), py::arg("L_max"), py::arg("converged"),
        "(R (L+1, J, n, n), i_conv (J,)) of the closed-form terminal correction, or None.");
  m.def("solve_stack", &solve_stack, py::arg("A"), py::arg("B"),
        "A_i^-1 B_i for every matrix of the stacks A (..., n, n), B (..., n, k) (LU with partial "
        "pivoting; a singular A_i gives inf or nan).");
}

}  // namespace lqtrack::bindings

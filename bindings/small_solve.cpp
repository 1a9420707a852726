// Small dense algebra of the off-line solver (lqtrack.solution.doubling, .continuous,
// .discrete): the algebraic Riccati, Lyapunov and Stein equations of every axis by doubling, the
// closed-form terminal correction of the finite horizon and the per-sample algebra on its window
// (gains, one-step residuals, the time-varying recursions' matrices), stacked solves, matrix
// exponentials and eigenvalues. The same iterations as the numpy formulation they replace,
// one axis after another in Eigen: on (2, 2) matrices numpy's per-call overhead was the whole
// cost (issue 16 §4, short problems). Arrays are C-contiguous (J, a, b) stacks; a function
// returns None where the method gives no answer, and the Python caller then falls back.
#include <pybind11/complex.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <complex>
#include <limits>
#include <stdexcept>
#include <string>
#include <type_traits>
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

// An (R, C) matrix type: fixed where R, C > 0, else stack-sized up to kSmall + 1 (the stacked
// solve's [I, c] right-hand side has n + 1 columns).
template <int R, int C>
using Mx = Eigen::Matrix<double, R, C,
                         (R == 1 && C != 1) ? Eigen::RowMajor : Eigen::ColMajor,
                         R == Eigen::Dynamic ? kSmall + 1 : R, C == Eigen::Dynamic ? kSmall + 1 : C>;

// f(std::integral_constant<int, N>{}) with N = n for the common sizes 1..4 (fully fixed-size
// Eigen code: on (2, 2) matrices the dynamic-size path was most of the per-sample cost), else
// N = Dynamic (stack-sized up to kSmall).
template <class F>
decltype(auto) by_size(py::ssize_t n, F&& f) {
  switch (n) {
    case 1: return f(std::integral_constant<int, 1>{});
    case 2: return f(std::integral_constant<int, 2>{});
    case 3: return f(std::integral_constant<int, 3>{});
    case 4: return f(std::integral_constant<int, 4>{});
    default: return f(std::integral_constant<int, Eigen::Dynamic>{});
  }
}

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
  if (!fits(Phi.a, Phi.a)) return correction<BigMat>(Phi, Winf, X0, Rinf, L, L_max, converged);
  return by_size(Phi.a, [&](auto N) {
    return correction<Mx<N.value, N.value>>(Phi, Winf, X0, Rinf, L, L_max, converged);
  });
}

// X_i = A_i^-1 B_i for stacks A (..., n, n), B (..., n, k): numpy.linalg.solve without its
// per-matrix dispatch, which dominated on thousands of (2, 2) systems.
template <class Mat, class Rhs>
void solve_each(const double* a, const double* b, double* x, py::ssize_t K, py::ssize_t n,
                py::ssize_t k) {
  for (py::ssize_t i = 0; i < K; ++i) {
    const Mat Ai = Eigen::Map<const RowMat>(a + i * n * n, n, n);
    const Rhs Bi = Eigen::Map<const RowMat>(b + i * n * k, n, k);
    put(x + i * n * k, Rhs(Ai.partialPivLu().solve(Bi)));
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
  if (fits(n, k - 1)) {
    by_size(n, [&](auto N) {
      solve_each<Mx<N.value, N.value>, Mx<N.value, Eigen::Dynamic>>(a.data(), b.data(),
                                                                    x.mutable_data(), K, n, k);
    });
  } else {
    solve_each<BigMat, BigMat>(a.data(), b.data(), x.mutable_data(), K, n, k);
  }
  return x;
}

// f(std::integral_constant<int, M>{}) with M = 1 (one input per axis, the common case) or
// Dynamic.
template <class F>
decltype(auto) by_inputs(py::ssize_t m, F&& f) {
  if (m == 1) return f(std::integral_constant<int, 1>{});
  return f(std::integral_constant<int, Eigen::Dynamic>{});
}

bool all_finite(const double* p, py::ssize_t size) {
  for (py::ssize_t i = 0; i < size; ++i) {
    if (!std::isfinite(p[i])) return false;
  }
  return true;
}

py::ssize_t count(const Array& a, int dims) {
  py::ssize_t K = 1;
  for (int i = 0; i < a.ndim() - dims; ++i) K *= a.shape(i);
  return K;
}

// The eigenvalues (J, n) (complex, in no particular order) of every matrix of a stack, by
// Eigen's real Schur decomposition; None if it does not converge or the input is not finite.
template <class Mat>
bool eig_each(const double* a, std::complex<double>* w, py::ssize_t K, py::ssize_t n) {
  Eigen::EigenSolver<Mat> es;
  for (py::ssize_t i = 0; i < K; ++i) {
    const Mat Ai = Eigen::Map<const RowMat>(a + i * n * n, n, n);
    es.compute(Ai, false);
    if (es.info() != Eigen::Success) return false;
    for (py::ssize_t r = 0; r < n; ++r) w[i * n + r] = es.eigenvalues()[r];
  }
  return true;
}

py::object eigvals_stack(const Array& a) {
  const Stack A(a, "A");
  need(A.a == A.b, "eigvals: A (J, n, n)");
  if (!all_finite(a.data(), a.size())) return py::none();
  py::array_t<std::complex<double>> w({A.J, A.a});
  const bool ok = fits(A.a, A.a) ? eig_each<SmallMat>(a.data(), w.mutable_data(), A.J, A.a)
                                 : eig_each<BigMat>(a.data(), w.mutable_data(), A.J, A.a);
  if (!ok) return py::none();
  return std::move(w);
}

// max(worst, |diff|), inf once an entry is not finite (std::max would drop a NaN, and the
// caller's test of the residual must then fail).
template <class Mat>
double worse(double worst, const Mat& diff) {
  if (!diff.allFinite()) return std::numeric_limits<double>::infinity();
  return std::max(worst, maxabs(diff));
}

// The gains of the discrete Riccati difference equation on the closed-form window and the
// residual of its exact one-step map (lqtrack.solution.discrete.finite_sweep_closed): for
// i = 0..L-1, from R_next = R[i + 1] (R (L+1, J, n, n)),
//   W = Pd + Bd^T R_next Bd,  [G, Kff] = -W^-1 [Bd^T R_next Ad, Bd^T],  Ac = Ad + Bd G,
//   err_j = max_i |sym(Qd + Ac^T R_next Ac + G^T Pd G) - R[i]|.
template <int N, int M>
py::object dare_window_sized(const Stack& Ad, const Stack& Bd, const Stack& Qd, const Stack& Pd,
                             const Array& r) {
  using NN = Mx<N, N>;
  using NM = Mx<N, M>;
  using MN = Mx<M, N>;
  using MM = Mx<M, M>;
  using Wide = Eigen::Matrix<double, M, Eigen::Dynamic, M == 1 ? Eigen::RowMajor : Eigen::ColMajor,
                             M == Eigen::Dynamic ? kSmall : M, 2 * kSmall>;  // [., Bd^T]
  const py::ssize_t J = Ad.J, n = Ad.a, m = Bd.b, L = r.shape(0) - 1;
  Array G({L, J, m, n}), K({L, J, m, n});
  py::array_t<double> err(J);
  Wide rhs(m, 2 * n);
  for (py::ssize_t j = 0; j < J; ++j) {
    const NN ad = Ad.at<NN>(j), qd = Qd.at<NN>(j);
    const NM bd = Bd.at<NM>(j);
    const MM pd = Pd.at<MM>(j);
    const MN bt = bd.transpose();
    double worst = 0.0;
    for (py::ssize_t i = 0; i < L; ++i) {
      const NN Rn = Eigen::Map<const RowMat>(r.data() + ((i + 1) * J + j) * n * n, n, n);
      const NN Ri = Eigen::Map<const RowMat>(r.data() + (i * J + j) * n * n, n, n);
      const MN BtR = bt * Rn;
      const MM W = pd + BtR * bd;
      rhs << BtR * ad, bt;
      const Wide GK = -W.partialPivLu().solve(rhs);
      const MN g = GK.leftCols(n), k = GK.rightCols(n);
      const NN Ac = ad + bd * g;
      const NN Rk = qd + Ac.transpose() * Rn * Ac + g.transpose() * pd * g;
      worst = worse(worst, NN(sym(Rk) - Ri));
      put(G.mutable_data() + (i * J + j) * m * n, g);
      put(K.mutable_data() + (i * J + j) * m * n, k);
    }
    err.mutable_at(j) = worst;
  }
  return py::make_tuple(G, K, err);
}

py::object dare_window(const Array& ad, const Array& bd, const Array& qd, const Array& pd,
                       const Array& r) {
  const Stack Ad(ad, "Ad"), Bd(bd, "Bd"), Qd(qd, "Qd"), Pd(pd, "Pd");
  const py::ssize_t J = Ad.J, n = Ad.a, m = Bd.b;
  need(Ad.b == n && Bd.J == J && Bd.a == n && Qd.J == J && Qd.a == n && Qd.b == n &&
           Pd.J == J && Pd.a == m && Pd.b == m && r.ndim() == 4 && r.shape(0) >= 1 &&
           r.shape(1) == J && r.shape(2) == n && r.shape(3) == n && fits(n, m),
       "dare_window: Ad (J, n, n), Bd (J, n, m), Qd (J, n, n), Pd (J, m, m), "
       "R (L+1, J, n, n), n, m <= 8");
  return by_size(n, [&](auto N) {
    return by_inputs(m, [&](auto M) {
      return dare_window_sized<N.value, M.value>(Ad, Bd, Qd, Pd, r);
    });
  });
}

// The residual of the exact one-step map on the closed-form window of the continuous problem
// (lqtrack.solution.continuous.riccati_finite): err_j = max_i |sym(Nn M^-1) - R[i+1]|,
// M = Psi11 + Psi12 R[i], Nn = Psi21 + Psi22 R[i], i = 0..L-1 (R (L+1, J, n, n), Psi (J, s, s)).
template <int N>
py::array_t<double> mobius_sized(const Stack& Psi, const Array& r) {
  using NN = Mx<N, N>;
  const py::ssize_t J = Psi.J, n = r.shape(2), L = r.shape(0) - 1;
  py::array_t<double> err(J);
  for (py::ssize_t j = 0; j < J; ++j) {
    const Eigen::Map<const RowMat> psi(Psi.arr.data() + j * Psi.a * Psi.b, Psi.a, Psi.b);
    const NN p11 = psi.block(0, 0, n, n), p12 = psi.block(0, n, n, n);
    const NN p21 = psi.block(n, 0, n, n), p22 = psi.block(n, n, n, n);
    double worst = 0.0;
    for (py::ssize_t i = 0; i < L; ++i) {
      const NN Ri = Eigen::Map<const RowMat>(r.data() + (i * J + j) * n * n, n, n);
      const NN Rn = Eigen::Map<const RowMat>(r.data() + ((i + 1) * J + j) * n * n, n, n);
      const NN M = p11 + p12 * Ri, Nn = p21 + p22 * Ri;
      const NN step = M.transpose().partialPivLu().solve(Nn.transpose()).transpose();
      worst = worse(worst, NN(sym(step) - Rn));
    }
    err.mutable_at(j) = worst;
  }
  return err;
}

py::array_t<double> mobius_residual(const Array& psi, const Array& r) {
  const Stack Psi(psi, "Psi");
  need(r.ndim() == 4 && r.shape(0) >= 1 && r.shape(1) == Psi.J && r.shape(2) == r.shape(3) &&
           Psi.a == Psi.b && Psi.a >= 2 * r.shape(2) && fits(r.shape(2), r.shape(2)),
       "mobius_residual: Psi (J, s, s), R (L+1, J, n, n), s >= 2 n, n <= 8");
  return by_size(r.shape(2), [&](auto N) { return mobius_sized<N.value>(Psi, r); });
}

// The time-varying recursions' matrices of the continuous problem on its window
// (lqtrack.solution.continuous.time_varying_h / time_varying_x), one pass over the samples i:
//   adjoint:  Phi_h_i = Psi22 - R[i] Psi12,  b_i = v_i - R[i] w_i                (i = 0..L-1)
//   state:    M_i = Psi11 + Psi12 R[i+1],  Minv_i = M_i^-1,  d_i = -M_i^-1 (Psi12 h_i + w_i)
// with R (L+1, J, n, n), w, v, h (L, J, n), Psi (J, s, s).
template <int N>
py::tuple tv_sized(const Stack& Psi, const Array& r, const Array& first, const Array& second,
                   bool state) {
  using NN = Mx<N, N>;
  using V = Mx<N, 1>;
  const py::ssize_t J = Psi.J, n = r.shape(2), L = r.shape(0) - 1;
  Array mats({L, J, n, n}), vecs({L, J, n});
  for (py::ssize_t j = 0; j < J; ++j) {
    const Eigen::Map<const RowMat> psi(Psi.arr.data() + j * Psi.a * Psi.b, Psi.a, Psi.b);
    const NN p11 = psi.block(0, 0, n, n), p12 = psi.block(0, n, n, n);
    const NN p22 = psi.block(n, n, n, n);
    for (py::ssize_t i = 0; i < L; ++i) {
      const py::ssize_t at = i * J + j;
      const NN R = Eigen::Map<const RowMat>(r.data() + (at + (state ? J : 0)) * n * n, n, n);
      const V a = Eigen::Map<const V>(first.data() + at * n, n);
      const V b = Eigen::Map<const V>(second.data() + at * n, n);
      if (state) {  // first = h_{k+1}, second = w_k
        const auto lu = NN(p11 + p12 * R).partialPivLu();
        put(mats.mutable_data() + at * n * n, NN(lu.inverse()));
        Eigen::Map<V>(vecs.mutable_data() + at * n, n) = -lu.solve(V(p12 * a + b));
      } else {  // first = w_k, second = v_k
        put(mats.mutable_data() + at * n * n, NN(p22 - R * p12));
        Eigen::Map<V>(vecs.mutable_data() + at * n, n) = b - R * a;
      }
    }
  }
  return py::make_tuple(mats, vecs);
}

py::tuple tv_terms(const Array& psi, const Array& r, const Array& first, const Array& second,
                   bool state) {
  const Stack Psi(psi, "Psi");
  const bool ok = r.ndim() == 4 && r.shape(0) >= 1 && r.shape(1) == Psi.J &&
                  r.shape(2) == r.shape(3) && Psi.a == Psi.b && Psi.a >= 2 * r.shape(2) &&
                  fits(r.shape(2), r.shape(2));
  need(ok, "tv_terms: Psi (J, s, s), R (L+1, J, n, n), s >= 2 n, n <= 8");
  for (const Array* x : {&first, &second}) {
    need(x->ndim() == 3 && x->shape(0) == r.shape(0) - 1 && x->shape(1) == Psi.J &&
             x->shape(2) == r.shape(2),
         "tv_terms: vectors (L, J, n)");
  }
  return by_size(r.shape(2), [&](auto N) {
    return tv_sized<N.value>(Psi, r, first, second, state);
  });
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
  m.def("small_eigvals", &eigvals_stack, py::arg("A"),
        "Eigenvalues (J, n) (complex, unordered) of a stack (J, n, n); None if the real Schur "
        "iteration does not converge or an entry is not finite.");
  m.def("small_dare_window", &dare_window, py::arg("Ad"), py::arg("Bd"), py::arg("Qd"),
        py::arg("Pd"), py::arg("R"),
        "(G, Kff (L, J, m, n), err (J,)) on the discrete closed-form window R (L+1, J, n, n): "
        "the gains from R[i+1] and the residual of the one-step map against R[i].");
  m.def("small_mobius_residual", &mobius_residual, py::arg("Psi"), py::arg("R"),
        "err (J,): the largest |Mobius step of R[i] by Psi - R[i+1]| over the window.");
  m.def("small_tv_terms", &tv_terms, py::arg("Psi"), py::arg("R"), py::arg("first"),
        py::arg("second"), py::arg("state"),
        "state=False: (Phi_h, b) of the adjoint from R[i], w, v; state=True: (M^-1, d) of the "
        "state from R[i+1], h_{k+1}, w (lqtrack.solution.continuous).");
}

}  // namespace lqtrack::bindings

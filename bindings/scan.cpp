// The off-line solver's linear recursions over many samples (lqtrack.solution.scan), run in C++
// on numpy buffers as they are: any strides on the sample and axis dimensions (a negative
// sample stride runs a recursion backwards, a zero one repeats a constant matrix), the last
// dimension (vectors) or last two (matrices) contiguous. One step per sample, the plain
// recursion itself, with the GIL released; the state size n is a template parameter for
// n = 1..8 so that the compiler unrolls the small products.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <stdexcept>
#include <string>
#include <vector>

namespace py = pybind11;

namespace lqtrack::bindings {
namespace {

constexpr int kMaxUnrolled = 8;
constexpr std::uint64_t kExponent = 0x7ff0000000000000ULL;

// A float64 array of up to 4 dimensions seen as (sample, axis, row[, col]) with element strides.
struct Strided {
  double* p = nullptr;
  py::ssize_t shape[4] = {0, 0, 0, 0};
  py::ssize_t stride[4] = {0, 0, 0, 0};
};

Strided view(const py::array& a, int ndim, int inner, bool writable, const char* what) {
  if (a.ndim() != ndim) {
    throw std::invalid_argument(std::string("scan: ") + what + " must have " +
                                std::to_string(ndim) + " dimensions, got " +
                                std::to_string(a.ndim()));
  }
  if (!py::isinstance<py::array_t<double>>(a)) {
    throw std::invalid_argument(std::string("scan: ") + what + " must be float64");
  }
  if (writable && !a.writeable()) {
    throw std::invalid_argument(std::string("scan: ") + what + " must be writable");
  }
  Strided v;
  v.p = static_cast<double*>(const_cast<void*>(a.data()));
  for (int d = 0; d < ndim; ++d) {
    v.shape[d] = a.shape(d);
    v.stride[d] = a.strides(d) / static_cast<py::ssize_t>(sizeof(double));
    if (a.strides(d) % static_cast<py::ssize_t>(sizeof(double)) != 0) {
      throw std::invalid_argument(std::string("scan: ") + what + " is not aligned to float64");
    }
  }
  // the innermost `inner` dimensions must be one contiguous row-major block (an empty array
  // has no layout to check: numpy gives it zero strides)
  py::ssize_t expect = 1;
  for (int d = ndim - 1; d >= ndim - inner && a.size() > 0; --d) {
    if (v.shape[d] > 1 && v.stride[d] != expect) {
      throw std::invalid_argument(std::string("scan: ") + what +
                                  ": the last dimensions must be contiguous");
    }
    expect *= v.shape[d];
  }
  return v;
}

void need(bool ok, const std::string& message) {
  if (!ok) throw std::invalid_argument("scan: " + message);
}

// One input term of a recursion: M_k X_k with M (sample, axis, n, b) and X (sample, axis, b),
// or X_k alone (no matrix, b = n).
struct Term {
  Strided M;
  Strided X;
  bool has_matrix = false;
  py::ssize_t b = 0;
};

constexpr py::ssize_t kBlock = 128;  // samples per block: inputs, then steps (the blocked pass)
                                     // or axis by axis (the fused pass)

// u[i, j] += M_{k0+i}[j] X[k0+i, j] for the block's samples (B = 0: u += X, no matrix);
// N, B > 0 fixed at compile time, -1 at run time. Axis by axis down the block, a constant M
// in registers.
template <int N, int B>
void add_term(double* u, const Term& t, py::ssize_t k0, py::ssize_t kb, py::ssize_t J,
              py::ssize_t n_rt) {
  const py::ssize_t n = N > 0 ? N : n_rt;
  const py::ssize_t b = B >= 0 ? B : t.b;
  const py::ssize_t xs = t.X.stride[0], us = J * n, ms = t.M.stride[0];
  for (py::ssize_t j = 0; j < J; ++j) {
    const double* x = t.X.p + k0 * xs + j * t.X.stride[1];
    double* uj = u + j * n;
    if constexpr (B == 0) {
      for (py::ssize_t i = 0; i < kb; ++i, x += xs, uj += us) {
        for (py::ssize_t r = 0; r < n; ++r) uj[r] += x[r];
      }
      continue;
    }
    const double* m = t.M.p + k0 * ms + j * t.M.stride[1];
    if constexpr (N > 0 && B > 0) {
      if (ms == 0) {
        double mm[N * B];
        for (int e = 0; e < N * B; ++e) mm[e] = m[e];
        for (py::ssize_t i = 0; i < kb; ++i, x += xs, uj += us) {
          for (int r = 0; r < N; ++r) {
            double s = mm[r * B] * x[0];
            for (int q = 1; q < B; ++q) s += mm[r * B + q] * x[q];
            uj[r] += s;
          }
        }
        continue;
      }
    }
    for (py::ssize_t i = 0; i < kb; ++i, x += xs, uj += us, m += ms) {
      for (py::ssize_t r = 0; r < n; ++r) {
        double s = m[r * b] * x[0];
        for (py::ssize_t q = 1; q < b; ++q) s += m[r * b + q] * x[q];
        uj[r] += s;
      }
    }
  }
}

template <int N, int B>
void dispatch_term(double* u, const Term& t, py::ssize_t k0, py::ssize_t kb, py::ssize_t J,
                   py::ssize_t n) {
  if constexpr (B > kMaxUnrolled) {
    add_term<N, -1>(u, t, k0, kb, J, n);
  } else {
    if (!t.has_matrix) {
      add_term<N, 0>(u, t, k0, kb, J, n);
    } else if (t.b == B) {
      add_term<N, B>(u, t, k0, kb, J, n);
    } else {
      dispatch_term<N, B + 1>(u, t, k0, kb, J, n);
    }
  }
}

// 1 where v is NaN or +-Inf (all exponent bits set): an integer test the compiler vectorises.
inline std::uint64_t nonfinite(double v) {
  std::uint64_t bits;
  std::memcpy(&bits, &v, sizeof bits);
  return static_cast<std::uint64_t>((bits & kExponent) == kExponent);
}

// A product read off the states as they are produced: Y[i] = M_i out[first + i] (+ Z[i]) for
// the rows i of Y, M (rows, axis, a, n) (sample stride 0 when constant), Y and Z (rows, axis, a).
struct Tap {
  Strided M;
  Strided Y;
  Strided Z;
  bool has_add = false;
  py::ssize_t first = 0;
  std::uint64_t bad = 0;
};

// The rows of one tap and axis: y = m x (+ z) down the samples, pointers stepped by the
// strides; m in registers when it is one constant row (u_ff = K h, y = D x, u = G x + u_ff).
template <int N, bool Add>
std::uint64_t tap_axis(const double* m, py::ssize_t ms, const double* x, py::ssize_t xs,
                       double* y, py::ssize_t ys, const double* z, py::ssize_t zs,
                       py::ssize_t rows, py::ssize_t a, py::ssize_t n_rt) {
  const py::ssize_t n = N > 0 ? N : n_rt;
  std::uint64_t bad = 0;
  if constexpr (N > 0) {
    if (a == 1 && ms == 0) {
      double mr[N];
      for (int c = 0; c < N; ++c) mr[c] = m[c];
      for (py::ssize_t q = 0; q < rows; ++q, x += xs, y += ys, z += zs) {
        double s = 0.0;
        for (int c = 0; c < N; ++c) s += mr[c] * x[c];
        if constexpr (Add) s += z[0];
        y[0] = s;
        bad |= nonfinite(s);
      }
      return bad;
    }
  }
  for (py::ssize_t q = 0; q < rows; ++q, m += ms, x += xs, y += ys, z += zs) {
    for (py::ssize_t r = 0; r < a; ++r) {
      double s = 0.0;
      for (py::ssize_t c = 0; c < n; ++c) s += m[r * n + c] * x[c];
      if constexpr (Add) s += z[r];
      y[r] = s;
      bad |= nonfinite(s);
    }
  }
  return bad;
}

// The taps' rows among the state rows [q0, q1) of out.
template <int N>
void tap_rows(Tap& t, const Strided& out, py::ssize_t q0, py::ssize_t q1, py::ssize_t J,
              py::ssize_t n) {
  const py::ssize_t lo = std::max(q0, t.first), hi = std::min(q1, t.first + t.Y.shape[0]);
  if (lo >= hi) return;
  const py::ssize_t i0 = lo - t.first, a = t.Y.shape[2];
  for (py::ssize_t j = 0; j < J; ++j) {
    const double* m = t.M.p + i0 * t.M.stride[0] + j * t.M.stride[1];
    const double* x = out.p + lo * out.stride[0] + j * out.stride[1];
    double* y = t.Y.p + i0 * t.Y.stride[0] + j * t.Y.stride[1];
    if (t.has_add) {
      const double* z = t.Z.p + i0 * t.Z.stride[0] + j * t.Z.stride[1];
      t.bad |= tap_axis<N, true>(m, t.M.stride[0], x, out.stride[0], y, t.Y.stride[0], z,
                                 t.Z.stride[0], hi - lo, a, n);
    } else {
      t.bad |= tap_axis<N, false>(m, t.M.stride[0], x, out.stride[0], y, t.Y.stride[0], y, 0,
                                  hi - lo, a, n);
    }
  }
}

// Non-finite entries among the state rows [q0, q1) of out.
template <int N>
std::uint64_t rows_bad(const Strided& out, py::ssize_t q0, py::ssize_t q1, py::ssize_t J,
                       py::ssize_t n_rt) {
  const py::ssize_t n = N > 0 ? N : n_rt;
  std::uint64_t bad = 0;
  for (py::ssize_t j = 0; j < J; ++j) {
    const double* x = out.p + q0 * out.stride[0] + j * out.stride[1];
    for (py::ssize_t q = q0; q < q1; ++q, x += out.stride[0]) {
      for (py::ssize_t r = 0; r < n; ++r) bad |= nonfinite(x[r]);
    }
  }
  return bad;
}

// One axis through a block, the state in registers from step to step: x_{i+1} = a x_i + u_i
// (a constant: copied into locals so that no store to out can alias it).
template <int N, bool ConstA>
std::uint64_t axis_steps(const double* a_at, py::ssize_t a_stride, const double* u,
                         py::ssize_t u_stride, double* x_row, py::ssize_t out_stride,
                         py::ssize_t kb) {
  double a_const[N * N];
  if constexpr (ConstA) {
    for (int e = 0; e < N * N; ++e) a_const[e] = a_at[e];
  }
  double x[N];
  for (int r = 0; r < N; ++r) x[r] = x_row[r];
  std::uint64_t bad = 0;
  for (py::ssize_t i = 0; i < kb; ++i, u += u_stride) {
    const double* a = ConstA ? a_const : a_at + i * a_stride;
    double y[N];
    for (int r = 0; r < N; ++r) {
      double s = a[r * N] * x[0];
      for (int c = 1; c < N; ++c) s += a[r * N + c] * x[c];
      y[r] = s + u[r];
    }
    double* dst = x_row + (i + 1) * out_stride;
    for (int r = 0; r < N; ++r) {
      dst[r] = x[r] = y[r];
      bad |= nonfinite(y[r]);  // off the chain of dependent products: free
    }
  }
  return bad;
}

// The shapes of the solver's long constant recursions, one input vector per output (p = m = 1):
// kR2: E1 r_k+1 + E0 r_k (the continuous adjoint); kHR2: F_h h_k + F_0 r_k + F_1 r_k+1 (the
// continuous trajectory); kR1: one matrix of width 1 (the discrete adjoint and trajectory);
// kC: the input added as it is.
enum Shape { kR2, kHR2, kR1, kC, kOther };

template <int N, int S>
constexpr int width(int t) {
  return S == kHR2 && t == 0 ? N : (S == kC ? N : 1);
}

template <int N, int S>
constexpr int terms_of() {
  return S == kR2 ? 2 : (S == kHR2 ? 3 : 1);
}

// u += M x for an (N, B) matrix m and a B-vector x.
template <int N, int B>
inline void add_product(double* u, const double* m, const double* x) {
  for (int r = 0; r < N; ++r) {
    double s = m[r * B] * x[0];
    for (int q = 1; q < B; ++q) s += m[r * B + q] * x[q];
    u[r] += s;
  }
}

// A tap of one output per axis with a constant row: the fused pass's form of Tap.
struct RowTap {
  const double* m;      // (J, n)
  double* y;            // the row of state 0 (may lie outside Y: only rows lo..hi-1 are used)
  const double* z;      // likewise, or nullptr
  py::ssize_t ys, yj, zs, zj, lo, hi;
  std::uint64_t bad;
};

template <int N>
inline void row_tap(RowTap& t, py::ssize_t q, py::ssize_t j, const double* x) {
  if (q < t.lo || q >= t.hi) return;
  const double* m = t.m + j * N;
  double s = 0.0;
  for (int c = 0; c < N; ++c) s += m[c] * x[c];
  if (t.z != nullptr) s += t.z[q * t.zs + j * t.zj];
  t.y[q * t.ys + j * t.yj] = s;
  t.bad |= nonfinite(s);
}

// The constant recursion of one of the shapes above in one pass, sample by sample: the inputs,
// the step of every axis, the taps and the finiteness test together, so that the work that does
// not depend on the state runs in the shadow of the chain of dependent products (one axis: its
// state in registers). The same arithmetic in the same order as the blocked pass.
template <int N, int S, bool One>
std::uint64_t recur_fused(const Strided& A, const std::vector<Term>& terms, const Strided& out,
                          std::vector<Tap>& taps, py::ssize_t L, py::ssize_t J) {
  constexpr int nt = terms_of<N, S>();
  std::vector<double> a(static_cast<std::size_t>(J * N * N));
  for (py::ssize_t j = 0; j < J; ++j) std::copy_n(A.p + j * A.stride[1], N * N, &a[j * N * N]);
  std::vector<double> m[3];
  const double* xp[3];
  py::ssize_t xs[3], xj[3];
  for (int t = 0; t < nt; ++t) {
    const Term& term = terms[t];
    xp[t] = term.X.p, xs[t] = term.X.stride[0], xj[t] = term.X.stride[1];
    if (S == kC) continue;
    for (py::ssize_t j = 0; j < J; ++j) {
      const double* mj = term.M.p + j * term.M.stride[1];
      m[t].insert(m[t].end(), mj, mj + N * term.b);
    }
  }
  std::vector<double> tap_m;
  std::vector<RowTap> rt;
  for (const Tap& t : taps) {
    RowTap r{nullptr, t.Y.p - t.first * t.Y.stride[0], nullptr, t.Y.stride[0], t.Y.stride[1],
             0, 0, t.first, t.first + t.Y.shape[0], 0};
    if (t.has_add) {
      r.z = t.Z.p - t.first * t.Z.stride[0], r.zs = t.Z.stride[0], r.zj = t.Z.stride[1];
    }
    rt.push_back(r);
  }
  tap_m.resize(static_cast<std::size_t>(taps.size() * J * N));
  for (std::size_t e = 0; e < taps.size(); ++e) {
    for (py::ssize_t j = 0; j < J; ++j) {
      std::copy_n(taps[e].M.p + j * taps[e].M.stride[1], N, &tap_m[(e * J + j) * N]);
    }
    rt[e].m = &tap_m[e * J * N];
  }
  std::vector<double> xs_all(static_cast<std::size_t>(J * N));
  for (py::ssize_t j = 0; j < J; ++j) {
    for (int r = 0; r < N; ++r) xs_all[j * N + r] = out.p[j * out.stride[1] + r];
  }
  double x1[N];
  for (int r = 0; r < N; ++r) x1[r] = xs_all[r];
  std::uint64_t bad = 0;
  for (py::ssize_t j = 0; j < J; ++j) {
    for (RowTap& t : rt) row_tap<N>(t, 0, j, &xs_all[j * N]);
    for (int r = 0; r < N; ++r) bad |= nonfinite(xs_all[j * N + r]);
  }
  // step k of axis j from its state x (in registers), in place
  auto step = [&](py::ssize_t k, py::ssize_t j, double* x) {
    double u[N];
    for (int r = 0; r < N; ++r) u[r] = 0.0;
    for (int t = 0; t < nt; ++t) {  // unrolled: nt is a constant
      const double* in = xp[t] + k * xs[t] + j * xj[t];
      if constexpr (S == kC) {
        for (int r = 0; r < N; ++r) u[r] += in[r];
      } else if (t == 0) {
        add_product<N, width<N, S>(0)>(u, &m[0][j * N * width<N, S>(0)], in);
      } else {
        add_product<N, 1>(u, &m[t][j * N], in);
      }
    }
    const double* aj = &a[j * N * N];
    double y[N];
    for (int r = 0; r < N; ++r) {
      double s = aj[r * N] * x[0];
      for (int c = 1; c < N; ++c) s += aj[r * N + c] * x[c];
      y[r] = s + u[r];
    }
    double* d = out.p + (k + 1) * out.stride[0] + j * out.stride[1];
    for (int r = 0; r < N; ++r) {
      d[r] = x[r] = y[r];
      bad |= nonfinite(y[r]);
    }
    for (RowTap& t : rt) row_tap<N>(t, k + 1, j, x);
  };
  if constexpr (One) {
    for (py::ssize_t k = 0; k < L; ++k) step(k, 0, x1);
  } else {
    // a block of samples axis by axis, each axis's state in registers through it (the block's
    // rows stay in cache for the next axis)
    for (py::ssize_t k0 = 0; k0 < L; k0 += kBlock) {
      const py::ssize_t k1 = std::min(L, k0 + kBlock);
      for (py::ssize_t j = 0; j < J; ++j) {
        double x[N];
        for (int r = 0; r < N; ++r) x[r] = xs_all[j * N + r];
        for (py::ssize_t k = k0; k < k1; ++k) step(k, j, x);
        for (int r = 0; r < N; ++r) xs_all[j * N + r] = x[r];
      }
    }
  }
  for (std::size_t e = 0; e < taps.size(); ++e) taps[e].bad |= rt[e].bad;
  return bad;
}

// The fused pass's shape of a constant recursion, or kOther (then the blocked pass).
template <int N>
int shape_of(const Strided& A, const std::vector<Term>& terms, const std::vector<Tap>& taps) {
  if (A.stride[0] != 0 || taps.size() > 2) return kOther;
  for (const Tap& t : taps) {
    if (t.Y.shape[2] != 1 || t.M.stride[0] != 0) return kOther;
  }
  for (const Term& t : terms) {
    if (t.has_matrix && t.M.stride[0] != 0) return kOther;
  }
  auto is = [&](std::size_t e, py::ssize_t b) {
    return terms[e].has_matrix && terms[e].b == b;
  };
  if (terms.size() == 2 && is(0, 1) && is(1, 1)) return kR2;
  if (terms.size() == 3 && is(0, N) && is(1, 1) && is(2, 1)) return kHR2;
  if (terms.size() == 1 && is(0, 1)) return kR1;
  if (terms.size() == 1 && !terms[0].has_matrix) return kC;
  return kOther;
}

template <int N, bool One>
std::uint64_t dispatch_fused(int shape, const Strided& A, const std::vector<Term>& terms,
                             const Strided& out, std::vector<Tap>& taps, py::ssize_t L,
                             py::ssize_t J) {
  switch (shape) {
    case kR2: return recur_fused<N, kR2, One>(A, terms, out, taps, L, J);
    case kHR2: return recur_fused<N, kHR2, One>(A, terms, out, taps, L, J);
    case kR1: return recur_fused<N, kR1, One>(A, terms, out, taps, L, J);
    default: return recur_fused<N, kC, One>(A, terms, out, taps, L, J);
  }
}

// x_{k+1} = A_k x_k + sum_t M_t,k X_t,k for k = 0..L-1 on every axis, x_0 already in out, and
// the taps on every state row. Block by block: first the inputs (independent of the state, so
// they run at full throughput), then the steps, whose chain of dependent products is all that
// remains sequential (each value tested for NaN and Inf as it is stored), then the taps on the
// block's rows while they are in cache. With several axes the steps run sample by sample across
// the axes, so that their independent chains overlap. Returns the non-finite flag of the states.
template <int N>
std::uint64_t recur(const Strided& A, const std::vector<Term>& terms, const Strided& out,
                    std::vector<Tap>& taps, py::ssize_t L, py::ssize_t J, py::ssize_t n_rt) {
  const py::ssize_t n = N > 0 ? N : n_rt;
  const bool const_a = A.stride[0] == 0;
  std::vector<double> input(static_cast<std::size_t>(kBlock * J * n));
  std::vector<double> a_const, xs;
  if (N > 0 && J > 1) {
    xs.resize(static_cast<std::size_t>(J * n));
    for (py::ssize_t j = 0; j < J; ++j) {
      for (py::ssize_t r = 0; r < n; ++r) xs[j * n + r] = out.p[j * out.stride[1] + r];
    }
    if (const_a) {
      a_const.resize(static_cast<std::size_t>(J * n * n));
      for (py::ssize_t j = 0; j < J; ++j) {
        std::copy_n(A.p + j * A.stride[1], n * n, a_const.data() + j * n * n);
      }
    }
  }
  for (Tap& t : taps) tap_rows<N>(t, out, 0, 1, J, n);
  std::uint64_t bad = rows_bad<N>(out, 0, 1, J, n);
  for (py::ssize_t k0 = 0; k0 < L; k0 += kBlock) {
    const py::ssize_t kb = std::min(kBlock, L - k0);
    std::fill(input.begin(), input.begin() + kb * J * n, 0.0);
    for (const Term& t : terms) dispatch_term<N, 1>(input.data(), t, k0, kb, J, n);
    if constexpr (N > 0) {
      if (J == 1) {
        double* x_row = out.p + k0 * out.stride[0];
        if (const_a) {
          bad |= axis_steps<N, true>(A.p, 0, input.data(), N, x_row, out.stride[0], kb);
        } else {
          bad |= axis_steps<N, false>(A.p + k0 * A.stride[0], A.stride[0], input.data(), N,
                                      x_row, out.stride[0], kb);
        }
      } else {
        const double* u = input.data();
        for (py::ssize_t i = 0; i < kb; ++i) {
          double* dst = out.p + (k0 + i + 1) * out.stride[0];
          const double* a_row = A.p + (k0 + i) * A.stride[0];
          for (py::ssize_t j = 0; j < J; ++j, u += N) {
            const double* a = const_a ? a_const.data() + j * N * N : a_row + j * A.stride[1];
            double* x = xs.data() + j * N;
            double y[N];
            for (int r = 0; r < N; ++r) {
              double s = a[r * N] * x[0];
              for (int c = 1; c < N; ++c) s += a[r * N + c] * x[c];
              y[r] = s + u[r];
            }
            double* d = dst + j * out.stride[1];
            for (int r = 0; r < N; ++r) {
              d[r] = x[r] = y[r];
              bad |= nonfinite(y[r]);
            }
          }
        }
      }
    } else {
      // n > 8: the products straight into the output row (the next row is not read yet)
      const double* u = input.data();
      for (py::ssize_t i = 0; i < kb; ++i) {
        const py::ssize_t k = k0 + i;
        for (py::ssize_t j = 0; j < J; ++j, u += n) {
          const double* x = out.p + k * out.stride[0] + j * out.stride[1];
          const double* a = A.p + k * A.stride[0] + j * A.stride[1];
          double* dst = out.p + (k + 1) * out.stride[0] + j * out.stride[1];
          for (py::ssize_t r = 0; r < n; ++r) {
            double s = a[r * n] * x[0];
            for (py::ssize_t c = 1; c < n; ++c) s += a[r * n + c] * x[c];
            dst[r] = s + u[r];
          }
        }
      }
      bad |= rows_bad<N>(out, k0 + 1, k0 + kb + 1, J, n);
    }
    for (Tap& t : taps) tap_rows<N>(t, out, k0 + 1, k0 + kb + 1, J, n);
  }
  return bad;
}

template <int N>
std::uint64_t dispatch_recur(int n, const Strided& A, const std::vector<Term>& terms,
                             const Strided& out, std::vector<Tap>& taps, py::ssize_t L,
                             py::ssize_t J) {
  if constexpr (N > kMaxUnrolled) {
    return recur<0>(A, terms, out, taps, L, J, n);
  } else {
    if (n != N) return dispatch_recur<N + 1>(n, A, terms, out, taps, L, J);
    const int shape = shape_of<N>(A, terms, taps);
    if (shape == kOther) return recur<N>(A, terms, out, taps, L, J, n);
    if (J == 1) return dispatch_fused<N, true>(shape, A, terms, out, taps, L, J);
    return dispatch_fused<N, false>(shape, A, terms, out, taps, L, J);
  }
}

// out_k = M_k x_k (+ z_k) on every axis: M (sample, axis, a, b), x (sample, axis, b), out and
// z (.., a); a and b are template parameters up to 8 (0: at run time). Returns the non-finite
// flag of out.
template <int Ar, int B>
std::uint64_t apply(const Strided& M, const Strided& x, const Strided& out, const Strided* z,
                    py::ssize_t L, py::ssize_t J, py::ssize_t a_rt, py::ssize_t b_rt) {
  const py::ssize_t a = Ar > 0 ? Ar : a_rt;
  const py::ssize_t b = B > 0 ? B : b_rt;
  std::uint64_t bad = 0;
  for (py::ssize_t k = 0; k < L; ++k) {
    for (py::ssize_t j = 0; j < J; ++j) {
      const double* m = M.p + k * M.stride[0] + j * M.stride[1];
      const double* v = x.p + k * x.stride[0] + j * x.stride[1];
      const double* add = z ? z->p + k * z->stride[0] + j * z->stride[1] : nullptr;
      double* y = out.p + k * out.stride[0] + j * out.stride[1];
      for (py::ssize_t r = 0; r < a; ++r) {
        double s = 0.0;
        for (py::ssize_t q = 0; q < b; ++q) s += m[r * b + q] * v[q];
        if (add) s += add[r];
        y[r] = s;
        bad |= nonfinite(s);
      }
    }
  }
  return bad;
}

template <int Ar, int B>
std::uint64_t dispatch_apply(int a, int b, const Strided& M, const Strided& x, const Strided& out,
                             const Strided* z, py::ssize_t L, py::ssize_t J) {
  if constexpr (Ar > kMaxUnrolled || B > kMaxUnrolled) {
    return apply<0, 0>(M, x, out, z, L, J, a, b);
  } else {
    if (a == Ar && b == B) return apply<Ar, B>(M, x, out, z, L, J, a, b);
    if (b == B) return dispatch_apply<Ar + 1, B>(a, b, M, x, out, z, L, J);
    return dispatch_apply<Ar, B + 1>(a, b, M, x, out, z, L, J);
  }
}

// A (J, n, n) or (L, J, n, n) as a 4-dimensional view (a constant matrix has sample stride 0).
Strided matrices(const py::array& a, py::ssize_t L, const char* what) {
  if (a.ndim() == 3) {
    Strided s = view(a, 3, 2, false, what);
    return Strided{s.p, {L, s.shape[0], s.shape[1], s.shape[2]},
                   {0, s.stride[0], s.stride[1], s.stride[2]}};
  }
  Strided s = view(a, 4, 2, false, what);
  need(s.shape[0] == L, std::string(what) + " has " + std::to_string(s.shape[0]) +
                            " samples, expected " + std::to_string(L));
  return s;
}

// A tap (M, Y, first, Z or None) of a recursion with L steps and states (L+1, J, n).
Tap tap_from(const py::handle item, py::ssize_t L, py::ssize_t J, py::ssize_t n) {
  const auto spec = item.cast<py::tuple>();
  need(spec.size() == 4, "a tap is (M, Y, first, Z or None)");
  Tap t;
  t.Y = view(spec[1].cast<py::array>(), 3, 1, true, "a tap's Y");
  t.first = spec[2].cast<py::ssize_t>();
  const py::ssize_t rows = t.Y.shape[0], a = t.Y.shape[2];
  need(t.first >= 0 && t.first + rows <= L + 1 && t.Y.shape[1] == J,
       "a tap's Y must be (rows, J, a) with first + rows <= L + 1");
  t.M = matrices(spec[0].cast<py::array>(), rows, "a tap's M");
  need(t.M.shape[1] == J && t.M.shape[2] == a && t.M.shape[3] == n,
       "a tap's M must be (J, a, n) or (rows, J, a, n) for its Y (rows, J, a)");
  t.has_add = !spec[3].is_none();
  if (t.has_add) {
    t.Z = view(spec[3].cast<py::array>(), 3, 1, false, "a tap's Z");
    need(t.Z.shape[0] == rows && t.Z.shape[1] == J && t.Z.shape[2] == a,
         "a tap's Z must be shaped as its Y");
  }
  return t;
}

py::list scan_recur(const py::array& A, const py::list& terms, const py::array& out,
                    const py::list& taps) {
  const Strided o = view(out, 3, 1, true, "out");
  const py::ssize_t L = o.shape[0] - 1, J = o.shape[1], n = o.shape[2];
  need(L >= 0, "out needs at least the start row");
  const Strided a = matrices(A, L, "A");
  need(a.shape[1] == J && a.shape[2] == n && a.shape[3] == n,
       "A must be (J, n, n) or (L, J, n, n) for out (L+1, J, n)");
  std::vector<Term> ts;
  for (const py::handle item : terms) {
    const auto pair = item.cast<py::tuple>();
    need(pair.size() == 2, "a term is (M or None, X)");
    Term t;
    t.X = view(pair[1].cast<py::array>(), 3, 1, false, "X");
    need(t.X.shape[0] == L && t.X.shape[1] == J, "a term's X must be (L, J, b)");
    t.b = t.X.shape[2];
    need(t.b >= 1, "a term's X needs at least one column");
    t.has_matrix = !pair[0].is_none();
    if (t.has_matrix) {
      t.M = matrices(pair[0].cast<py::array>(), L, "M");
      need(t.M.shape[1] == J && t.M.shape[2] == n && t.M.shape[3] == t.b,
           "a term's M must be (J, n, b) or (L, J, n, b) for X (L, J, b)");
    } else {
      need(t.b == n, "a term without M must be (L, J, n)");
    }
    ts.push_back(t);
  }
  std::vector<Tap> tp;
  for (const py::handle item : taps) tp.push_back(tap_from(item, L, J, n));
  std::uint64_t bad = 0;
  {
    py::gil_scoped_release release;
    bad = dispatch_recur<1>(static_cast<int>(n), a, ts, o, tp, L, J);
  }
  py::list finite;
  finite.append(bad == 0);
  for (const Tap& t : tp) finite.append(t.bad == 0);
  return finite;
}

bool scan_apply(const py::array& M, const py::array& x, const py::array& out,
                const py::object& add) {
  const Strided o = view(out, 3, 1, true, "out");
  const Strided v = view(x, 3, 1, false, "x");
  const py::ssize_t L = v.shape[0], J = v.shape[1], b = v.shape[2];
  const Strided m = matrices(M, L, "M");
  need(m.shape[1] == J && m.shape[3] == b, "M must be (J, a, b) or (L, J, a, b) for x (L, J, b)");
  need(o.shape[0] == L && o.shape[1] == J && o.shape[2] == m.shape[2], "out must be (L, J, a)");
  Strided z;
  const bool has_add = !add.is_none();
  if (has_add) {
    z = view(add.cast<py::array>(), 3, 1, false, "add");
    need(z.shape[0] == L && z.shape[1] == J && z.shape[2] == m.shape[2], "add must be (L, J, a)");
  }
  py::gil_scoped_release release;
  const std::uint64_t bad = dispatch_apply<1, 1>(static_cast<int>(m.shape[2]),
                                                 static_cast<int>(b), m, v, o,
                                                 has_add ? &z : nullptr, L, J);
  return bad == 0;
}

// out[k] = row for every k: out (K, size) C-contiguous, row (size,); rows of up to 8 values
// copied from registers (a copy call per row of a few values was the cost).
template <int S>
void fill_fixed(double* dst, const double* row, py::ssize_t K, py::ssize_t size) {
  if constexpr (S > kMaxUnrolled) {
    for (py::ssize_t k = 0; k < K; ++k, dst += size) std::copy_n(row, size, dst);
  } else {
    if (size != S) return fill_fixed<S + 1>(dst, row, K, size);
    double v[S];
    for (int e = 0; e < S; ++e) v[e] = row[e];
    for (py::ssize_t k = 0; k < K; ++k, dst += S) {
      for (int e = 0; e < S; ++e) dst[e] = v[e];
    }
  }
}

void fill_rows(const py::array& out, const py::array& row) {
  const Strided o = view(out, 2, 2, true, "fill_rows: out");
  const Strided r = view(row, 1, 1, false, "fill_rows: row");
  const py::ssize_t K = o.shape[0], size = o.shape[1];
  need(r.shape[0] == size, "fill_rows: row must have out's row size");
  py::gil_scoped_release release;
  fill_fixed<1>(o.p, r.p, K, size);
}

}  // namespace

void bind_scan(py::module_& m) {
  m.def("scan_recur", &scan_recur, py::arg("A"), py::arg("terms"), py::arg("out"),
        py::arg("taps") = py::list(),
        "out[k+1] = A_k out[k] + sum over terms (M, X) of M_k X[k] (X[k] alone for M None), "
        "k = 0..L-1, from out[0]; A and M (J, ., .) constant or (L, J, ., .) per sample. "
        "Each tap (M, Y, first, Z or None): Y[i] = M_i out[first + i] (+ Z[i]). Returns "
        "[states finite, each tap's Y finite].");
  m.def("scan_apply", &scan_apply, py::arg("M"), py::arg("x"), py::arg("out"),
        py::arg("add") = py::none(),
        "out[k, j] = M_k[j] x[k, j] (+ add[k, j]); M (J, a, b) constant or (L, J, a, b) per "
        "sample. Returns whether out is finite.");
  m.def("fill_rows", &fill_rows, py::arg("out"), py::arg("row"),
        "out[k] = row for every row of a C-contiguous (K, size) array.");
}

}  // namespace lqtrack::bindings

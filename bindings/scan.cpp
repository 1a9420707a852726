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
#include <stdexcept>
#include <string>
#include <vector>

namespace py = pybind11;

namespace lqtrack::bindings {
namespace {

constexpr int kMaxUnrolled = 8;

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

constexpr py::ssize_t kBlock = 128;  // samples whose inputs are formed before their steps

// u[i, j] += M_{k0+i}[j] X[k0+i, j] for the block's samples (B = 0: u += X, no matrix);
// N, B > 0 fixed at compile time, -1 at run time.
template <int N, int B>
void add_term(double* u, const Term& t, py::ssize_t k0, py::ssize_t kb, py::ssize_t J,
              py::ssize_t n_rt) {
  const py::ssize_t n = N > 0 ? N : n_rt;
  const py::ssize_t b = B >= 0 ? B : t.b;
  for (py::ssize_t i = 0; i < kb; ++i) {
    const double* xi = t.X.p + (k0 + i) * t.X.stride[0];
    const double* mi = t.M.p + (k0 + i) * t.M.stride[0];
    for (py::ssize_t j = 0; j < J; ++j, u += n) {
      const double* x = xi + j * t.X.stride[1];
      if constexpr (B == 0) {
        for (py::ssize_t r = 0; r < n; ++r) u[r] += x[r];
      } else {
        const double* m = mi + j * t.M.stride[1];
        for (py::ssize_t r = 0; r < n; ++r) {
          double s = m[r * b] * x[0];
          for (py::ssize_t q = 1; q < b; ++q) s += m[r * b + q] * x[q];
          u[r] += s;
        }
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

// x_{k+1} = A_k x_k + sum_t M_t,k X_t,k for k = 0..L-1 on every axis, x_0 already in out.
// Block by block: first the inputs (independent of the state, so they run at full throughput),
// then the steps, whose chain of dependent products is all that remains sequential.
template <int N>
void recur(const Strided& A, const std::vector<Term>& terms, const Strided& out, py::ssize_t L,
           py::ssize_t J, py::ssize_t n_rt) {
  const py::ssize_t n = N > 0 ? N : n_rt;
  std::vector<double> input(static_cast<std::size_t>(kBlock * J * n));
  for (py::ssize_t k0 = 0; k0 < L; k0 += kBlock) {
    const py::ssize_t kb = std::min(kBlock, L - k0);
    std::fill(input.begin(), input.begin() + kb * J * n, 0.0);
    for (const Term& t : terms) dispatch_term<N, 1>(input.data(), t, k0, kb, J, n);
    if constexpr (N > 0) {
      // axis by axis through the block, the state in registers from step to step (the block's
      // rows of every axis stay in cache meanwhile)
      for (py::ssize_t j = 0; j < J; ++j) {
        const double* u = input.data() + j * N;
        const double* x0 = out.p + k0 * out.stride[0] + j * out.stride[1];
        double x[N];
        for (int r = 0; r < N; ++r) x[r] = x0[r];
        for (py::ssize_t i = 0; i < kb; ++i, u += J * N) {
          const double* a = A.p + (k0 + i) * A.stride[0] + j * A.stride[1];
          double y[N];
          for (int r = 0; r < N; ++r) {
            double s = a[r * N] * x[0];
            for (int c = 1; c < N; ++c) s += a[r * N + c] * x[c];
            y[r] = s + u[r];
          }
          double* dst = out.p + (k0 + i + 1) * out.stride[0] + j * out.stride[1];
          for (int r = 0; r < N; ++r) dst[r] = x[r] = y[r];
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
    }
  }
}

template <int N>
void dispatch_recur(int n, const Strided& A, const std::vector<Term>& terms, const Strided& out,
                    py::ssize_t L, py::ssize_t J) {
  if constexpr (N > kMaxUnrolled) {
    recur<0>(A, terms, out, L, J, n);
  } else {
    if (n == N) {
      recur<N>(A, terms, out, L, J, n);
    } else {
      dispatch_recur<N + 1>(n, A, terms, out, L, J);
    }
  }
}

// out_k = M_k x_k on every axis: M (sample, axis, a, b), x (sample, axis, b), out (.., a);
// a and b are template parameters up to 8 (0: at run time).
template <int Ar, int B>
void apply(const Strided& M, const Strided& x, const Strided& out, py::ssize_t L, py::ssize_t J,
           py::ssize_t a_rt, py::ssize_t b_rt) {
  const py::ssize_t a = Ar > 0 ? Ar : a_rt;
  const py::ssize_t b = B > 0 ? B : b_rt;
  for (py::ssize_t k = 0; k < L; ++k) {
    for (py::ssize_t j = 0; j < J; ++j) {
      const double* m = M.p + k * M.stride[0] + j * M.stride[1];
      const double* v = x.p + k * x.stride[0] + j * x.stride[1];
      double* y = out.p + k * out.stride[0] + j * out.stride[1];
      for (py::ssize_t r = 0; r < a; ++r) {
        double s = 0.0;
        for (py::ssize_t q = 0; q < b; ++q) s += m[r * b + q] * v[q];
        y[r] = s;
      }
    }
  }
}

template <int Ar, int B>
void dispatch_apply(int a, int b, const Strided& M, const Strided& x, const Strided& out,
                    py::ssize_t L, py::ssize_t J) {
  if constexpr (Ar > kMaxUnrolled || B > kMaxUnrolled) {
    apply<0, 0>(M, x, out, L, J, a, b);
  } else {
    if (a == Ar && b == B) {
      apply<Ar, B>(M, x, out, L, J, a, b);
    } else if (b == B) {
      dispatch_apply<Ar + 1, B>(a, b, M, x, out, L, J);
    } else {
      dispatch_apply<Ar, B + 1>(a, b, M, x, out, L, J);
    }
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

void scan_recur(const py::array& A, const py::list& terms, const py::array& out) {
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
  py::gil_scoped_release release;
  dispatch_recur<1>(static_cast<int>(n), a, ts, o, L, J);
}

void scan_apply(const py::array& M, const py::array& x, const py::array& out) {
  const Strided o = view(out, 3, 1, true, "out");
  const Strided v = view(x, 3, 1, false, "x");
  const py::ssize_t L = v.shape[0], J = v.shape[1], b = v.shape[2];
  const Strided m = matrices(M, L, "M");
  need(m.shape[1] == J && m.shape[3] == b, "M must be (J, a, b) or (L, J, a, b) for x (L, J, b)");
  need(o.shape[0] == L && o.shape[1] == J && o.shape[2] == m.shape[2], "out must be (L, J, a)");
  py::gil_scoped_release release;
  dispatch_apply<1, 1>(static_cast<int>(m.shape[2]), static_cast<int>(b), m, v, o, L, J);
}

}  // namespace

void bind_scan(py::module_& m) {
  m.def("scan_recur", &scan_recur, py::arg("A"), py::arg("terms"), py::arg("out"),
        "out[k+1] = A_k out[k] + sum over terms (M, X) of M_k X[k] (X[k] alone for M None), "
        "k = 0..L-1, from out[0]; A and M (J, ., .) constant or (L, J, ., .) per sample.");
  m.def("scan_apply", &scan_apply, py::arg("M"), py::arg("x"), py::arg("out"),
        "out[k, j] = M_k[j] x[k, j]; M (J, a, b) constant or (L, J, a, b) per sample.");
}

}  // namespace lqtrack::bindings

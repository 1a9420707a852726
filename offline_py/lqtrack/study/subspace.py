"""Subspace identification of a general LTI model (the `lti` option of `lqtrack identify`).

PO-MOESP (past-outputs MOESP): from an input r_k and outputs z_k of a system

    x_{k+1} = A x_k + B r_k,  z_k = C x_k + D r_k + e_k,

the extended observability matrix is the column space of the projection of the future outputs
onto the past inputs and outputs, after the future inputs are removed (an LQ factorisation of
the block-Hankel matrices); A and C follow from its shift structure, B, D and x_0 from a linear
least squares on the data. Consistent for any output noise independent of r, which is why
closed-loop data are identified here through the exogenous reference: the closed loop r ->
(y, v) is an open-loop problem, and the plant v -> y follows from it (`plant_from_loop`).
docs/method.md, "General LTI models", gives the equations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import linalg, signal

from lqtrack.errors import InputError


@dataclass
class StateSpace:
    """A discrete model x+ = A x + B u, y = C x + D u at period T."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    T: float

    @property
    def order(self) -> int:
        return self.A.shape[0]

    def simulate(self, u: np.ndarray, x0: np.ndarray | None = None) -> np.ndarray:
        """The outputs (N, p) for inputs u (N,) or (N, m), from x0 (default rest)."""
        u = np.asarray(u, float).reshape(len(u), -1)
        x = np.zeros(self.order) if x0 is None else np.asarray(x0, float)
        _, y, _ = signal.dlsim((self.A, self.B, self.C, self.D, self.T), u, x0=x)
        return np.asarray(y, float).reshape(len(u), -1)

    def frequency_response(self, w: np.ndarray) -> np.ndarray:
        """G(e^{i w T}) (len(w), p, m) at angular frequencies w [rad/s]."""
        n = self.order
        out = []
        for z in np.exp(1j * np.asarray(w, float) * self.T):
            out.append(self.C @ np.linalg.solve(z * np.eye(n) - self.A, self.B) + self.D)
        return np.array(out)


def _hankel(x: np.ndarray, first: int, rows: int, cols: int) -> np.ndarray:
    """Block-Hankel matrix of x (N, d): block row i holds x_{first+i} .. x_{first+i+cols-1}."""
    return np.vstack([x[first + i:first + i + cols].T for i in range(rows)])


@dataclass
class Moesp:
    """The model, the singular values that chose its order, and x0 of the data."""

    model: StateSpace
    singular_values: np.ndarray
    x0: np.ndarray


def moesp(u: np.ndarray, y: np.ndarray, T: float, *, order: int | None = None,
          horizon: int = 15, max_order: int = 10) -> Moesp:
    """PO-MOESP of inputs u (N,) or (N, m) and outputs y (N, p). `horizon` s block rows past
    and future; `order` n, or None: the largest drop between successive singular values among
    the first max_order (log scale)."""
    u = np.asarray(u, float).reshape(len(u), -1)
    y = np.asarray(y, float).reshape(len(y), -1)
    N, m = u.shape
    p = y.shape[1]
    s = horizon
    cols = N - 2 * s + 1
    if cols < 10 * s * (m + p):
        raise InputError(f"subspace identification: {N} samples are too few for horizon {s} "
                         f"(expected at least {10 * s * (m + p) + 2 * s - 1})")
    # scale every channel to unit RMS: the SVD then weighs them alike (undone below)
    su = np.sqrt(np.mean(u**2, axis=0))
    sy = np.sqrt(np.mean(y**2, axis=0))
    if np.any(su == 0) or np.any(sy == 0):
        raise InputError("subspace identification: an input or output is identically zero")
    un, yn = u / su, y / sy
    Up, Uf = _hankel(un, 0, s, cols), _hankel(un, s, s, cols)
    Yp, Yf = _hankel(yn, 0, s, cols), _hankel(yn, s, s, cols)
    H = np.vstack([Uf, Up, Yp, Yf])
    L = linalg.qr(H.T, mode="r")[0][:H.shape[0]].T  # H = L Q, L lower triangular
    a, b = s * m, s * m + s * (m + p)
    L32 = L[b:, a:b]
    U, sv, _ = np.linalg.svd(L32, full_matrices=False)
    limit = min(max_order, s * p - 1, len(sv) - 1)
    if order is None:
        drop = np.log(sv[:limit]) - np.log(sv[1:limit + 1])
        order = int(np.argmax(drop)) + 1
    if not 1 <= order <= limit:
        raise InputError(f"subspace identification: order {order}: expected 1..{limit} "
                         f"(horizon {s})")
    n = order
    G = U[:, :n] * np.sqrt(sv[:n])  # the extended observability matrix, s p x n
    C = G[:p]
    A = np.linalg.lstsq(G[:-p], G[p:], rcond=None)[0]
    B, D, x0 = _bd_x0(A, C, un, yn)
    model = StateSpace(A, B / su[None, :], C * sy[:, None], D * sy[:, None] / su[None, :], T)
    return Moesp(model, sv, x0)


def _bd_x0(A: np.ndarray, C: np.ndarray, u: np.ndarray, y: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """B, D and x0 by least squares: y_k is linear in them once A and C are fixed."""
    N, m = u.shape
    p, n = C.shape
    cols = []
    # x0: the free response C A^k e_i; B: u convolved with the Markov parameters C A^(k-1) e_i
    Ak = np.eye(n)
    free = np.empty((N, p, n))
    for k in range(N):
        free[k] = C @ Ak
        Ak = A @ Ak
    cols += [free[:, :, i].reshape(-1) for i in range(n)]
    markov = np.concatenate([np.zeros((1, p, n)), free[:-1]])  # h_k = C A^(k-1), h_0 = 0
    for j in range(m):
        for i in range(n):
            resp = np.column_stack([signal.fftconvolve(u[:, j], markov[:, ell, i])[:N]
                                    for ell in range(p)])
            cols.append(resp.reshape(-1))
    for j in range(m):  # D[:, j]: u_j passed straight to output l
        for ell in range(p):
            c = np.zeros((N, p))
            c[:, ell] = u[:, j]
            cols.append(c.reshape(-1))
    theta = np.linalg.lstsq(np.column_stack(cols), y.reshape(-1), rcond=None)[0]
    x0 = theta[:n]
    B = theta[n:n + n * m].reshape(m, n).T
    D = theta[n + n * m:].reshape(m, p).T
    return B, D, x0


def plant_from_loop(loop: StateSpace) -> StateSpace:
    """The plant v -> y from the closed loop r -> (y, v) (outputs in that order), for a
    controller that passes r straight to v (the P servo v = Kp (r - y)): with
    x+ = Acl x + Bcl r, v = Cv x + Dv r, the plant x+ = A x + B v has B = Bcl / Dv and
    A = Acl - B Cv, whatever the controller; y = Cy x + (Dy / Dv) v."""
    Dv = float(loop.D[1, 0])
    if abs(Dv) < 1e-12:
        raise InputError("subspace identification: the reference does not reach the valve "
                         "signal directly (a delayed controller): the plant is not separable")
    B = loop.B / Dv
    A = loop.A - B @ loop.C[1:2]
    return StateSpace(A, B, loop.C[0:1], np.array([[loop.D[0, 0] / Dv]]), loop.T)


def to_continuous(m: StateSpace) -> tuple[np.ndarray, np.ndarray]:
    """(Ac, Bc) whose ZOH sampling at T is (A, B): the block logarithm
    log [[A, B], [0, I]] / T = [[Ac, Bc], [0, 0]]."""
    n, k = m.B.shape
    M = np.block([[m.A, m.B], [np.zeros((k, n)), np.eye(k)]])
    ev = np.linalg.eigvals(m.A)
    if np.any((np.abs(ev.imag) < 1e-12) & (ev.real <= 0)):
        raise InputError("subspace identification: the sampled model has a pole on the "
                         "negative real axis: no continuous model samples to it")
    L = linalg.logm(M) / m.T
    if np.max(np.abs(np.imag(L))) > 1e-9 * max(1.0, np.max(np.abs(L))):
        raise InputError("subspace identification: the sampled model has no real "
                         "continuous-time logarithm")
    L = np.real(L)
    return L[:n, :n], L[:n, n:]


def continuous_observable(m: StateSpace) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Ac, Bc, Cc) of the continuous model in the state x~ = [C; C Ac; ...; C Ac^{n-1}] x (one
    output): x~ = (y, y', ..., y^(n-1)) where the model's first Markov parameters vanish, so
    the state has a meaning a user can read (the hydraulic joint: (q, q', q''), as (7)-(9)),
    and Cc = [1, 0, ..., 0]."""
    Ac, Bc = to_continuous(m)
    n = m.order
    O = np.vstack([m.C @ np.linalg.matrix_power(Ac, i) for i in range(n)])
    if np.linalg.cond(O) > 1e12:
        raise InputError("subspace identification: the identified model is not observable "
                         "from its output (choose a lower order)")
    Oi = np.linalg.inv(O)
    return O @ Ac @ Oi, O @ Bc, m.C @ Oi

"""The preview kernel: the feedforward of a constant-gain law as a finite window of the reference.

With a constant closed loop the adjoint (17) is a constant-coefficient backward recursion, so
u_ff_k is a linear function of the reference from sample k onwards (docs/method.md, "Preview
mode"):

- continuous method: h_k = Phi h_{k+1} + E1 r_{k+1} + E0 r_k with Phi = e^{A_cl^T T}
  (lqtrack.solution.continuous.adjoint_steps) and u_ff_k = -P^-1 B^T h_k (13), so
  u_ff_k = sum_i W_i r_{k+i} with W_0 = K E0, W_i = K (Phi^i E0 + Phi^(i-1) E1), K = -P^-1 B^T;
- discrete method: h_k = A_cl^T h_{k+1} - T D^T Q r_k and u_ff_k = Kff h_{k+1}
  (lqtrack.solution.discrete), so W_0 = 0 and W_i = -Kff (A_cl^T)^(i-1) T D^T Q.

Beyond the program's last sample the reference is held (the terminal "hold" of
lqtrack.solution.solver.solve), which makes the infinite sum exact for a program of any length.
The kernel is cut at the first power with ||Phi^L||_2 < tol; what is left out is
K Phi^L h_{k+L} (continuous) or Kff Phi^(L-1) h_{k+L} (discrete), bounded by
||K Phi^L||_2 max_k |h_k| -- the window a relative error bound needs follows from that.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lqtrack.errors import InputError
from lqtrack.solution import continuous as ct
from lqtrack.solution import discrete as dt

MAX_WINDOW = 1 << 20  # lqtrack::kMaxPreview: kernel rows the runtime accepts
DEFAULT_TOL = 1e-13  # ||Phi^L||_2 at which the kernel is cut


@dataclass(frozen=True)
class Kernel:
    """W (L, J, m, p): u_ff_k = sum_i W[i] r_{k+i}; Phi (J, n, n) the backward step of h;
    Kout (J, m, n) the map from the left-out h_{k+L} to u_ff (K Phi^L or Kff Phi^(L-1)'s
    leading factor); tol the cut; decay ||Phi^L||_2 (max over axes) at the cut."""

    W: np.ndarray
    Phi: np.ndarray
    K: np.ndarray
    tol: float
    decay: float
    discrete: bool

    @property
    def L(self) -> int:
        return int(self.W.shape[0])

    def tail_gain(self, L: int) -> float:
        """||K Phi^L||_2 (continuous) or ||Kff Phi^(L-1)||_2 (discrete), max over axes: the
        factor of max|h| that a window of L samples leaves out."""
        e = L - 1 if self.discrete else L
        P = np.linalg.matrix_power(self.Phi, max(e, 0))
        return float(np.linalg.norm(self.K @ P, ord=2, axis=(1, 2)).max())


def closed_loop(model_A: np.ndarray, model_B: np.ndarray, G: np.ndarray, T: float,
                discrete: bool) -> np.ndarray:
    """A_cl of the constant gain G (J, m, n): A + B G, or Ad + Bd G for the ZOH plant."""
    if discrete:
        Ad, Bd = dt.zoh(model_A, model_B, T)
        return Ad + Bd @ G
    return model_A + model_B @ G


def kernel(pb: ct.Problem, G: np.ndarray, discrete: bool, tol: float = DEFAULT_TOL,
           Kff: np.ndarray | None = None) -> Kernel:
    """The preview kernel of the constant gain G (J, m, n) on problem pb (its r unused).

    discrete: Kff (J, m, n) is the feedforward map of lqtrack.solution.discrete (-W^-1 Bd^T for
    the LQ gain, -(T P)^-1 Bd^T for a fixed one)."""
    if not (np.isfinite(tol) and 0.0 < tol < 1.0):
        raise InputError(f"preview: tolerance = {tol!r}, expected 0 < tol < 1")
    J, n, _ = pb.A.shape
    DQ = ct.tr(pb.D) @ pb.Q
    if discrete:
        if Kff is None:
            raise InputError("preview: the discrete kernel needs the feedforward map Kff")
        Ad, Bd = dt.zoh(pb.A, pb.B, pb.T)
        Phi = ct.tr(Ad + Bd @ G)
        K = Kff
        first = np.zeros_like(Kff @ DQ)        # W_0 = 0: u_ff_k = Kff h_{k+1}
        step_in = -pb.T * DQ                   # h_k gains -T D^T Q r_k
    else:
        Phi, E1, E0 = ct.adjoint_steps(pb, pb.A + pb.B @ G)
        K = -np.linalg.solve(pb.P, ct.tr(pb.B))
        first = K @ E0
    rho = max(float(np.abs(np.linalg.eigvals(Phi[j])).max()) for j in range(J))
    if rho >= 1.0:
        raise InputError(f"preview: the closed loop is not stable (spectral radius {rho:.6g} of "
                         f"A_cl^T), the kernel does not decay")
    W = [first]
    Pk = np.broadcast_to(np.eye(n), (J, n, n)).copy()  # Phi^(i-1) for row i
    decay = 1.0
    while True:
        i = len(W)
        if discrete:
            W.append(K @ Pk @ step_in)
        else:
            W.append(K @ (Pk @ Phi @ E0 + Pk @ E1))
        Pk = Pk @ Phi  # now Phi^i
        decay = float(np.linalg.norm(Pk, ord=2, axis=(1, 2)).max())
        if decay < tol:
            break
        if i + 1 >= MAX_WINDOW:
            raise InputError(f"preview: ||(A_cl^T)^k|| is still {decay:.3g} at k = {i + 1}: the "
                             f"window would exceed {MAX_WINDOW} samples (tolerance {tol:g})")
    return Kernel(W=np.array(W), Phi=Phi, K=K, tol=float(tol), decay=decay, discrete=discrete)


def window_for(k: Kernel, h_max: float, uff_max: float, rel: float = 1e-9) -> int:
    """Fewest kernel rows whose left-out tail is at most rel * uff_max for |h| <= h_max."""
    if uff_max <= 0.0 or h_max <= 0.0:
        return 1
    for L in range(1, k.L + 1):
        if k.tail_gain(L) * h_max <= rel * uff_max:
            return L
    return k.L


def feedforward(W: np.ndarray, r: np.ndarray) -> np.ndarray:
    """u_ff (N, J, m) = sum_i W[i] r_{k+i}, r (N, J, p) held after its last sample: what the
    runtime computes on line, here for the tests and `lqtrack check`."""
    N = r.shape[0]
    L = W.shape[0]
    pad = np.concatenate([r, np.broadcast_to(r[-1], (L, *r.shape[1:]))])
    out = np.zeros((N, W.shape[1], W.shape[2]))
    for i in range(L):
        out += np.einsum("jmp,kjp->kjm", W[i], pad[i : i + N])
    return out


def kernel_of(sol: object, tol: float = DEFAULT_TOL) -> Kernel:
    """The kernel of a constant-gain lqtrack.solution.solver.Solution (horizon "infinite" or a
    fixed feedback; not the acceleration feedforward, whose u_ff is not from h)."""
    G = sol.G  # type: ignore[attr-defined]
    if G.shape[0] != 1:
        raise InputError("preview: needs constant gains (horizon = \"infinite\" or a fixed "
                         "feedback); this solution's gain varies near t_f")
    if sol.accel_ff:  # type: ignore[attr-defined]
        raise InputError("preview: the acceleration feedforward (21)-(25) is not from h")
    pls = sol.plants  # type: ignore[attr-defined]
    A = np.array([pl.A for pl in pls])
    B = np.array([pl.B for pl in pls])
    D = np.array([pl.D for pl in pls])
    T = float(sol.T)  # type: ignore[attr-defined]
    pb = ct.Problem(A=A, B=B, D=D, Q=sol.Q, P=sol.P, S=sol.S,  # type: ignore[attr-defined]
                    r=np.zeros((1, A.shape[0], D.shape[1])), T=T)
    discrete = sol.method == "discrete"  # type: ignore[attr-defined]
    Kff = None
    if discrete:
        Ad, Bd = dt.zoh(A, B, T)
        if sol.feedback:  # type: ignore[attr-defined]
            Kff = -np.linalg.solve(T * pb.P, ct.tr(Bd))
        else:
            _, Kff = dt.gains(pb, Ad, Bd, sol.R[0])  # type: ignore[attr-defined]
    return kernel(pb, G[0], discrete, tol, Kff)

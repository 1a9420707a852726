"""solve()'s tables and predicted trajectory, made chunk by chunk (memory bounded by a chunk).

Where the gain is constant (a fixed feedback, the infinite horizon, and the finite horizon
before its gain starts to vary), the adjoint h (17) and the trajectory (19) are constant-
coefficient recursions (lqtrack.solution.scan). h runs backwards from t_f and x forwards from
x0, so the samples are cut into chunks and:

1. backward pass: h is run chunk by chunk from the end, keeping only its value at each
   chunk's first sample (a checkpoint, J n numbers per chunk);
2. forward pass: each chunk's h is run again from the checkpoint that ends it (the same
   computation, so the same numbers), then u_ff, x (carried from the previous chunk), y and u
   are formed and handed on, and the chunk's arrays dropped.

The finite horizon's time-varying part near t_f (as long as R takes to converge, a few
thousand samples, independent of N) is solved whole, by the same functions solve() uses.
Without a stabilizing steady state, and for the stiff continuous case (sub-sampled grid) and
§4's acceleration feedforward, the solution is made whole by solve() and handed out in chunks.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from lqtrack.job.validate import finite, stable_closed_loop
from lqtrack.solution import continuous as ct
from lqtrack.solution import discrete as dt
from lqtrack.solution import scan
from lqtrack.solution.continuous import mv, tr
from lqtrack.solution.threads import one_blas_thread

Block = dict[str, np.ndarray]


@dataclass(frozen=True)
class StreamSolution:
    """What solve() returns, in blocks: blocks(chunk) yields (k0, {"h", "u_ff" and, with the
    trajectory, "x_opt", "y_opt", "u_opt"; "G" when Ng = N}) for rows k0.. in order."""

    N: int
    J: int
    n: int
    m: int
    p: int
    Ng: int
    G0: np.ndarray  # (1, J, m, n): the gain of sample 0 (the constant gain when Ng = 1)
    trajectory: bool
    blocks: Callable[[int], Iterator[tuple[int, Block]]]


def solve_stream(plant: Any, reference: Any, Q: Any = 1.0, P: Any = 1.0, S: Any = 0.0,
                 method: str = "continuous", horizon: str = "finite", feedback: Any = None,
                 accel_ff: bool = False, x0: Any = None, terminal: str = "boundary",
                 predict: bool = True) -> StreamSolution:
    """solve() (same arguments and checks) as a StreamSolution."""
    from lqtrack.solution import solver

    with one_blas_thread():
        return _solve_stream(solver, plant, reference, Q, P, S, method, horizon, feedback,
                             accel_ff, x0, terminal, predict)


def _solve_stream(solver, plant, reference, Q, P, S, method, horizon, feedback, accel_ff, x0,
                  terminal, predict) -> StreamSolution:
    pb, _plants, G_fixed, _x_ref, x_start = solver.prepare(
        plant, reference, Q, P, S, method, horizon, feedback, accel_ff, x0, terminal)
    N, J, n, m, p = pb.shape
    x_start = x_start if predict else None
    whole = accel_ff or (method == "continuous" and ct.substeps(pb) > 1)
    if not whole:
        seg = (_continuous if method == "continuous" else _discrete)(
            pb, horizon, G_fixed, terminal)
        whole = seg is None
    if whole:
        sol = solver.solve(plant, reference, Q=Q, P=P, S=S, method=method, horizon=horizon,
                           feedback=feedback, accel_ff=accel_ff, x0=x0, terminal=terminal,
                           predict=predict)
        return StreamSolution(N, J, n, m, p, sol.G.shape[0], sol.G[:1].copy(), predict,
                              lambda chunk: _sliced(sol, chunk))
    return StreamSolution(N, J, n, m, p, N if seg.tail is not None else 1, seg.G0[None],
                          predict, lambda chunk: _one_thread(seg.blocks(chunk, x_start)))


def _one_thread(blocks: Iterator[tuple[int, Block]]) -> Iterator[tuple[int, Block]]:
    """Each block computed with one BLAS thread (lqtrack.solution.threads); the caller's own
    work between blocks (writing them) runs under its own setting."""
    while True:
        with one_blas_thread():
            item = next(blocks, None)
        if item is None:
            return
        yield item


def _sliced(sol: Any, chunk: int) -> Iterator[tuple[int, Block]]:
    names = ("h", "u_ff") + (("x_opt", "y_opt", "u_opt") if sol.x_opt is not None else ())
    for k0 in range(0, sol.N, chunk):
        b = {s: getattr(sol, s)[k0:k0 + chunk] for s in names}
        if sol.G.shape[0] > 1:
            b["G"] = sol.G[k0:k0 + chunk]
        yield k0, b


@dataclass
class _Tail:
    """The time-varying part, rows K..N-1: G (N-K, J, m, n), h (N-K, J, n), u_ff, and how to
    run x forwards from x_K."""

    K: int
    G: np.ndarray
    h: np.ndarray
    u_ff: np.ndarray
    forward: Callable[[np.ndarray], np.ndarray]


@dataclass
class _Segment:
    """Constant gain G0 on rows [0, K) (K = N without a tail), then the tail.

    back(k0, e, h_e) -> h_k0..h_e; uff(hseg, L) -> u_ff of the segment's first L rows;
    fwd(k0, L, x_k0, hseg, useg) -> x_k0..x_{k0+L}. h is known at E (h_E), x is stepped up
    to sample X (the last row, or K when a tail follows)."""

    pb: Any
    G0: np.ndarray  # (J, m, n)
    K: int
    E: int
    h_E: np.ndarray
    back: Callable
    uff: Callable
    fwd: Callable
    tail: _Tail | None

    def blocks(self, chunk: int, x0: np.ndarray | None) -> Iterator[tuple[int, Block]]:
        chunk = max(1, int(chunk))
        pb, K, E = self.pb, self.K, self.E
        N = pb.r.shape[0]
        X = K if self.tail is not None else N - 1
        starts = list(range(0, K, chunk))
        # checkpoints: h at each chunk's first sample; scan's recursions are the plain loop,
        # so a chunk run again from its checkpoint gives the numbers of the first run
        ck: dict[int, np.ndarray] = {}
        first = None

        def start_at(e: int) -> np.ndarray:
            return self.h_E if e == E else ck[e]

        for k0 in reversed(starts):  # 1. backward: the checkpoints
            e = min(k0 + chunk, E)
            hseg = self.back(k0, e, start_at(e))
            ck[k0] = hseg[0].copy()
            if k0 == 0:
                first = hseg
            del hseg
        x = x0
        for k0 in starts:  # 2. forward
            k1 = min(k0 + chunk, K)
            e = min(k1, E)
            hseg = first if k0 == 0 else self.back(k0, e, start_at(e))
            first = None
            ck.pop(k0, None)
            useg = self.uff(hseg, k1 - k0)
            b = {"h": hseg[: k1 - k0], "u_ff": useg}
            if x is not None:
                L = min(k1, X) - k0
                xseg = self.fwd(k0, L, x, hseg, useg)
                xs = xseg[: k1 - k0]
                b.update(_outputs(pb, self.G0, xs, useg))
                x = xseg[k1 - k0] if L == k1 - k0 else None
            if self.tail is not None:
                b["G"] = _rows(self.G0, k1 - k0)
            for name, arr in b.items():
                finite(name, arr)
            yield k0, b
            del b, hseg, useg
        if self.tail is None:
            return
        t = self.tail
        if K == 0:
            x = x0
        xt = None if x0 is None else t.forward(x)
        for a in range(0, N - K, chunk):
            c = slice(a, min(N - K, a + chunk))
            b = {"G": t.G[c], "h": t.h[c], "u_ff": t.u_ff[c]}
            if xt is not None:
                xs = xt[c]
                b["x_opt"] = xs
                b["y_opt"] = scan.apply(pb.D, xs)
                b["u_opt"] = np.einsum("kjmn,kjn->kjm", t.G[c], xs) + t.u_ff[c]
            for name, arr in b.items():
                finite(name, arr)
            yield K + a, b


def _rows(G0: np.ndarray, L: int) -> np.ndarray:
    out = np.empty((L, *G0.shape))
    scan.fill_rows(out, G0)
    return out


def _outputs(pb: Any, G0: np.ndarray, x: np.ndarray, u_ff: np.ndarray) -> Block:
    return {"x_opt": x, "y_opt": scan.apply(pb.D, x), "u_opt": scan.apply(G0, x) + u_ff}


# ---------------------------------------------------------------------------- continuous


def _continuous(pb: Any, horizon: str, G_fixed: np.ndarray | None, terminal: str):
    N, J, n, _, _ = pb.shape
    h_end = -mv(tr(pb.D) @ pb.S, pb.r[N - 1])  # (18)
    Kff = -np.linalg.solve(pb.P, tr(pb.B))  # u_ff = -P^-1 B^T h (13)
    tail = None
    if G_fixed is not None or horizon == "infinite":
        G = G_fixed if G_fixed is not None else ct.gain(pb, ct.are(pb, check=True))
        Ac = pb.A + pb.B @ G
        for j in range(J):
            stable_closed_loop(Ac[j], j, discrete=False)
        if terminal == "hold":  # 0 = -Ac^T h + D^T Q r(t_f), (17) at rest
            rhs = mv(tr(pb.D) @ pb.Q, pb.r[N - 1])
            h_end = np.linalg.solve(tr(Ac), rhs[..., None])[..., 0]
        K, E, h_E = N, N - 1, h_end
    else:
        R_inf = ct.are(pb, check=False)
        if R_inf is None:
            return None
        R_tail, K, _ = ct.riccati_finite(pb, R_inf)
        R_tail = np.ascontiguousarray(R_tail)
        pt = replace(pb, r=pb.r[K:])
        h_t = np.empty((N - K, J, n))
        h_t[-1] = h_end
        ct.time_varying_h(pt, R_tail, 0, h_t)
        G_t = ct.gain(pb, R_tail)

        def forward(xK: np.ndarray) -> np.ndarray:
            x_t = np.empty((N - K, J, n))
            x_t[0] = xK
            ct.time_varying_x(pt, R_tail, 0, h_t, x_t)
            return x_t

        tail = _Tail(K, G_t, h_t, scan.apply(Kff, h_t), forward)
        G = ct.gain(pb, R_inf)
        Ac = pb.A + pb.B @ G
        E, h_E = K, h_t[0]
    Phi, E1, E0 = ct.adjoint_steps(pb, Ac)
    PhiX, Fh, F0, F1 = ct.forward_steps(pb, Ac)
    r = pb.r

    def back(k0, e, h_e):
        return scan.backward_affine(Phi, E1, E0, r[k0:e + 1], h_e)

    def uff(hseg, L):
        return scan.apply(Kff, hseg[:L])

    def fwd(k0, L, x_k0, hseg, useg):
        terms = [(Fh, hseg[:L]), (F0, r[k0:k0 + L]), (F1, r[k0 + 1:k0 + L + 1])]
        return scan.forward_terms(PhiX, terms, x_k0)

    return _Segment(pb, G, K, E, h_E, back, uff, fwd, tail)


# ------------------------------------------------------------------------------ discrete

_WINDOW = 4096  # first guess of the finite horizon's time-varying length, in samples


def _discrete(pb: Any, horizon: str, G_fixed: np.ndarray | None, terminal: str):
    N, J, n, _, _ = pb.shape
    Ad, Bd = dt.zoh(pb.A, pb.B, pb.T)
    h_N = -mv(tr(pb.D) @ pb.S, pb.r[N - 1])
    tail = None
    if G_fixed is not None or horizon == "infinite":
        if G_fixed is not None:
            G = G_fixed
            # the discrete analogue of -P^-1 B^T h for a gain that is not LQ-optimal
            Kff = -np.linalg.solve(pb.T * pb.P, tr(Bd))
        else:
            G, Kff = dt.gains(pb, Ad, Bd, dt.dare(pb, Ad, Bd, check=True))
        Ac = Ad + Bd @ G
        for j in range(J):
            stable_closed_loop(Ac[j], j, discrete=True)
        if terminal == "hold":  # h = Ac^T h - T D^T Q r(t_f) at rest
            rhs = -pb.T * mv(tr(pb.D) @ pb.Q, pb.r[N - 1])
            h_N = np.linalg.solve(np.eye(n) - tr(Ac), rhs[..., None])[..., 0]
        K, E, h_E = N, N, h_N
    else:
        R_inf = dt.dare(pb, Ad, Bd, check=False)
        W = min(N, _WINDOW)
        while True:  # the sweep on the last W samples, W grown until every axis converged
            ks, Gw, Kw, _Rw, hw = dt.finite_sweep_closed(
                replace(pb, r=pb.r[N - W:]), Ad, Bd, R_inf)
            if W == N or ks.min() > 0:
                break
            W = min(N, 4 * W)
        lo = int(ks.min())
        K = N - W + lo
        pt = replace(pb, r=pb.r[K:])
        h_t = hw[lo:].copy()  # h_K..h_N
        for j in range(J):
            kj = int(ks[j]) - lo
            if kj > 0:  # this axis converged later than the first: its constant-gain h
                Acj = Ad[j : j + 1] + Bd[j : j + 1] @ Gw[lo, j : j + 1]
                hj = dt.h_constant(pt.axis(j), Acj, kj, h_t[kj, j : j + 1])
                h_t[: kj + 1, j] = hj[:, 0]
        G_t = Gw[lo:].copy()
        K_t = Kw[lo:]
        u_t = np.einsum("kjmn,kjn->kjm", K_t, h_t[1:])
        ks_t = ks - lo

        def forward(xK: np.ndarray) -> np.ndarray:
            return dt.simulate(Ad, Bd, G_t, u_t, xK, ks_t)

        tail = _Tail(K, G_t, h_t[:-1], u_t, forward)
        G, Kff = Gw[0].copy(), Kw[0].copy()  # the constant gains (every axis before ks)
        del Gw, Kw, hw, _Rw
        Ac = Ad + Bd @ G
        E, h_E = K, h_t[0]
    AcT = tr(Ac)
    DQT = pb.T * tr(pb.D) @ pb.Q
    r = pb.r

    def back(k0, e, h_e):
        return scan.backward_terms(AcT, [(-DQT, r[k0:e])], h_e)

    def uff(hseg, L):
        return scan.apply(Kff, hseg[1:L + 1])

    def fwd(k0, L, x_k0, hseg, useg):
        return scan.forward_terms(Ac, [(Bd, useg[:L])], x_k0)

    return _Segment(pb, G, K, E, h_E, back, uff, fwd, tail)

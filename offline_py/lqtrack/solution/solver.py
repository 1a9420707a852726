"""lqtrack.solve: the off-line LQ tracking solution on the controller grid (paper §3, §4, §6).

The control law the tables encode is u_k = G_k x_k + u_ff_k (13): in continuous time
u_ff = -P^-1 B^T h with G from (14)-(16) and h from (17)-(18); the discrete counterpart is in
lqtrack.solution.discrete. See docs/method.md.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Any

import numpy as np

from lqtrack.errors import InputError
from lqtrack.job.validate import finite, stable_closed_loop
from lqtrack.model.plants import Plant, is_double_integrator
from lqtrack.model.references import Reference
from lqtrack.solution import continuous as ct
from lqtrack.solution import discrete as dt
from lqtrack.solution import scan
from lqtrack.solution.scan import Tap
from lqtrack.solution.threads import one_blas_thread
from lqtrack.solution.weights import definite, per_axis


class RiccatiTable:
    """R(t_k) kept as R_inf (J, n, n) before sample k_lo and the samples tail = R[k_lo:]."""

    def __init__(self, N: int, k_lo: int, tail: np.ndarray, R_inf: np.ndarray | None) -> None:
        self.N, self.k_lo, self.tail, self.R_inf = N, k_lo, tail, R_inf

    def full(self) -> np.ndarray:
        out = np.empty((self.N, *self.tail.shape[1:]))
        if self.k_lo > 0:
            out[: self.k_lo] = self.R_inf
        out[self.k_lo :] = self.tail
        return out


@dataclass(frozen=True)
class Solution:
    """Tables and predicted optimal trajectory, arrays laid out (sample, axis, ...).

    G (Ng, J, m, n) with Ng = 1 (constant gain) or N; h (N, J, n); u_ff (N, J, m);
    x_opt, y_opt, u_opt: the optimal trajectory (19) from x0 under u_k = G_k x_k + u_ff_k.
    R (Ng, J, n, n) is the Riccati solution (None for a fixed feedback).
    """

    t: np.ndarray
    T: float
    G: np.ndarray
    h: np.ndarray
    u_ff: np.ndarray
    x_opt: np.ndarray | None
    y_opt: np.ndarray | None
    u_opt: np.ndarray | None
    plants: tuple[Plant, ...]
    Q: np.ndarray
    P: np.ndarray
    S: np.ndarray
    method: str
    horizon: str
    riccati: Any = None  # np.ndarray or RiccatiTable; read it through the property R
    feedback: bool = False
    accel_ff: bool = False
    x_ref: np.ndarray | None = None

    @property
    def N(self) -> int:
        return int(self.t.shape[0])

    @property
    def J(self) -> int:
        return int(self.h.shape[1])

    @cached_property
    def R(self) -> np.ndarray | None:
        """Riccati solution (Ng, J, n, n) of (15)-(16) (discrete: of the difference equation);
        None for a fixed feedback. Materialised on first use."""
        if isinstance(self.riccati, RiccatiTable):
            return self.riccati.full()
        return self.riccati

    def gain_at(self, k: int) -> np.ndarray:
        """G_k (J, m, n) for sample k."""
        return self.G[0] if self.G.shape[0] == 1 else self.G[k]


def _plants(plant: Plant | Sequence[Plant], J: int) -> tuple[Plant, ...]:
    if isinstance(plant, Plant):
        return (plant,) * J
    plants = tuple(plant)
    if len(plants) != J or not all(isinstance(p, Plant) for p in plants):
        raise InputError(
            f"solve: plant must be one Plant or a sequence of {J} Plants (one per axis)"
        )
    n, m, p = plants[0].n, plants[0].m, plants[0].p
    for j, pl in enumerate(plants):
        if (pl.n, pl.m, pl.p) != (n, m, p):
            raise InputError(
                f"solve: plant of axis {j} has (n, m, p) = {(pl.n, pl.m, pl.p)}, axis 0 has "
                f"{(n, m, p)}: every axis must have the same dimensions"
            )
    return plants


def _reference_array(reference: Reference, p: int) -> np.ndarray:
    r = np.asarray(reference.r, dtype=np.float64)
    if r.ndim == 2:
        if p != 1:
            raise InputError(
                f"solve: the plant has {p} outputs per axis but the reference has one value per "
                "axis; give r as (N, J, p)"
            )
        r = r[:, :, None]
    if r.ndim != 3 or r.shape[2] != p:
        raise InputError(f"solve: reference r must be (N, J) or (N, J, {p}), got {r.shape}")
    if r.shape[0] < 2:
        raise InputError("solve: the reference needs at least 2 samples")
    # a Reference checked its samples when it was made and froze them (read-only)
    if reference.r.flags.writeable and not np.all(np.isfinite(r)):
        raise InputError("solve: the reference contains NaN or Inf")
    return r


def _per_axis_gain(value: Any, J: int, m: int, n: int, name: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"solve: {name} is not numeric ({exc})") from None
    if arr.shape == (m, n):
        arr = np.broadcast_to(arr, (J, m, n)).copy()
    if arr.shape != (J, m, n):
        raise InputError(f"solve: {name} must be ({m}, {n}) or ({J}, {m}, {n}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"solve: {name} contains NaN or Inf")
    return arr


def solve(
    plant: Plant | Sequence[Plant],
    reference: Reference,
    Q: Any = 1.0,
    P: Any = 1.0,
    S: Any = 0.0,
    method: str = "continuous",
    horizon: str = "finite",
    feedback: Any = None,
    accel_ff: bool = False,
    x0: Any = None,
    terminal: str = "boundary",
    predict: bool = True,
) -> Solution:
    """Solve the LQ tracking problem (10)-(19) for every axis of `reference`.

    method "continuous": the paper's (15)-(18), sampled exactly for a reference affine between
    samples; "discrete": the ZOH plant at the sample period (lqtrack.solution.discrete). horizon
    "finite": time-varying G from R(t_f) = D^T S D (16); "infinite": the steady G. feedback: a
    fixed gain (m, n) or (J, m, n), u = G x, with h from the adjoint of A + B G (§6). accel_ff:
    §4's acceleration feedforward (21)-(25), u = rddot + G (x - x_ref), on the double integrator.
    x0: initial state of the predicted trajectory, (n,) or (J, n); default: at rest on r_0
    (minimum-norm x with D x = r_0). terminal: "boundary" = h(t_f) from (18), the paper's
    choice; "hold" (horizon="infinite" or feedback= only) = h(t_f) of the reference held at
    r(t_f) for ever after, the steady solution of (17), so the end of the table holds the
    final position instead of letting go of it. predict=False skips the predicted trajectory
    (x_opt, y_opt, u_opt are then None): the tables alone.
    """
    with one_blas_thread():
        return _solve(plant, reference, Q, P, S, method, horizon, feedback, accel_ff, x0,
                      terminal, predict)


def _solve(plant, reference, Q, P, S, method, horizon, feedback, accel_ff, x0, terminal,
           predict) -> Solution:
    pb, plants, G_fixed, x_ref, x_start = prepare(
        plant, reference, Q, P, S, method, horizon, feedback, accel_ff, x0, terminal)
    T = pb.T
    x_start = x_start if predict else None
    path = _continuous if method == "continuous" else _discrete
    # every recursion and product tests what it writes (scan's names); G here
    G, R, h, u_ff, x, y, u = path(pb, horizon, G_fixed, accel_ff, x_ref, reference, x_start,
                                  terminal)
    # before k_const every gain is G[0] (the steady gain of the finite horizon's early part)
    k_const = R.k_lo if isinstance(R, RiccatiTable) and G.shape[0] == R.N else 0
    finite("G", G if k_const == 0 else G[k_const - 1 :])
    return Solution(
        t=reference.t,
        T=T,
        G=G,
        h=h,
        u_ff=u_ff,
        x_opt=x,
        y_opt=y,
        u_opt=u,
        plants=plants,
        Q=pb.Q,
        P=pb.P,
        S=pb.S,
        method=method,
        horizon=horizon,
        riccati=R,
        feedback=G_fixed is not None,
        accel_ff=bool(accel_ff),
        x_ref=x_ref,
    )


def prepare(plant, reference, Q, P, S, method, horizon, feedback, accel_ff, x0, terminal):
    """solve's checks of its arguments -> (problem, plants, fixed gain or None, x_ref or None,
    x_start (J, n)); shared with lqtrack.solution.stream."""
    if method not in ("continuous", "discrete"):
        raise InputError(f"solve: method must be 'continuous' or 'discrete', got {method!r}")
    if horizon not in ("finite", "infinite"):
        raise InputError(f"solve: horizon must be 'finite' or 'infinite', got {horizon!r}")
    if terminal not in ("boundary", "hold"):
        raise InputError(f"solve: terminal must be 'boundary' or 'hold', got {terminal!r}")
    if terminal == "hold" and horizon == "finite" and feedback is None:
        raise InputError("solve: terminal='hold' needs horizon='infinite' or a fixed feedback")
    if not isinstance(reference, Reference):
        raise InputError("solve: reference must be an lqtrack.model.references.Reference")
    J = reference.J
    plants = _plants(plant, J)
    n, m, p = plants[0].n, plants[0].m, plants[0].p
    r = _reference_array(reference, p)
    T = float(reference.T)
    if not np.isfinite(T) or T <= 0.0:
        raise InputError(f"solve: the sample period T must be > 0, got {T}")
    Qa = per_axis(Q, J, p, "Q")
    Pa = per_axis(P, J, m, "P")
    Sa = per_axis(S, J, p, "S")
    pb = ct.Problem(
        A=np.array([pl.A for pl in plants]),
        B=np.array([pl.B for pl in plants]),
        D=np.array([pl.D for pl in plants]),
        Q=Qa,
        P=Pa,
        S=Sa,
        r=r,
        T=T,
    )
    ct.weights_checked(pb)
    definite(pb.Q, pb.P, pb.S)

    G_fixed = None
    if feedback is not None:
        if accel_ff:
            raise InputError("solve: feedback= and accel_ff=True cannot be combined")
        G_fixed = _per_axis_gain(feedback, J, m, n, "feedback")

    x_ref = None
    if accel_ff:
        if not all(is_double_integrator(pl) for pl in plants):
            raise InputError(
                "solve: accel_ff=True needs the double integrator (3)-(4) on every axis (§4)"
            )
        if reference.rdot is None or reference.rddot is None:
            raise InputError(
                "solve: accel_ff=True needs a reference with analytic rdot and rddot; this one "
                "has corners (use polyline(..., blend=...) or accel_ff=False)"
            )
        x_ref = np.stack([r[:, :, 0], np.asarray(reference.rdot, dtype=np.float64)], -1)

    if x0 is None:
        x_start = _at_rest(pb.D, r[0])
        if x_ref is not None:
            x_start = x_ref[0].copy()
    else:
        x_start = np.array(x0, dtype=np.float64)
        if x_start.shape == (n,):
            x_start = np.broadcast_to(x_start, (J, n)).copy()
        if x_start.shape != (J, n) or not np.all(np.isfinite(x_start)):
            raise InputError(f"solve: x0 must be finite, ({n},) or ({J}, {n}), got {x_start.shape}")

    return pb, plants, G_fixed, x_ref, x_start


def _at_rest(D: np.ndarray, r0: np.ndarray) -> np.ndarray:
    """Minimum-norm x with D x = r0 per axis: for one output (D a row d) x = d r0 / (d . d),
    without the pseudo-inverse's SVD (the same when d != 0, its one singular value)."""
    if D.shape[1] == 1:
        dd = np.einsum("jn,jn->j", D[:, 0], D[:, 0])
        if np.all(dd > 0.0):
            return D[:, 0] * (r0[:, 0] / dd)[:, None]
    return np.einsum("jnp,jp->jn", np.linalg.pinv(D), r0)


def _trajectory_arrays(pb, x0):
    """x, y, u (N, J, .) to be filled, or Nones without a start state (tables only)."""
    if x0 is None:
        return None, None, None
    N, J, n, m, p = pb.shape
    return np.empty((N, J, n)), np.empty((N, J, p)), np.empty((N, J, m))


def _outputs(pb, G, x, u_ff):
    """y = D x and u = G x + u_ff of a trajectory made whole (x None: Nones)."""
    if x is None:
        return None, None
    return (scan.apply(pb.D, x, name="y_opt"),
            _law(G, x, add=u_ff))


def _continuous(pb, horizon, G_fixed, accel_ff, x_ref, reference, x_start, terminal):
    N, J, n, _, p = pb.shape
    nsub = ct.substeps(pb)
    work = replace(pb, r=np.zeros_like(pb.r)) if accel_ff else pb
    dx0 = x_start - x_ref[0] if accel_ff and x_start is not None else x_start
    if nsub > 1:
        # stiff for one sample: solve on a grid nsub times finer (r stays linear), keep samples
        tf = np.arange((N - 1) * nsub + 1) / nsub
        r_fine = np.stack(
            [[np.interp(tf, np.arange(N), work.r[:, j, i]) for i in range(p)] for j in range(J)]
        ).transpose(2, 0, 1)
        fine = replace(work, r=r_fine, T=pb.T / nsub, psi=None)
        G, R, *rows = _continuous_grid(fine, horizon, G_fixed, dx0, terminal)
        pick = slice(None, None, nsub)
        G = G if G.shape[0] == 1 else G[pick].copy()
        if isinstance(R, RiccatiTable):
            R = R.full()[pick].copy()
        h, u_ff, x, y, u = (None if a is None else a[pick].copy() for a in rows)
    else:
        G, R, h, u_ff, x, y, u = _continuous_grid(work, horizon, G_fixed, dx0, terminal)
    if accel_ff:
        # u = rddot + G (x - x_ref) = G x + u_ff (25); h of the sub-problems (23)-(24) is 0
        rddot = np.asarray(reference.rddot, dtype=np.float64)[:, :, None]
        u_ff = rddot - _law(G, x_ref)
        finite("u_ff", u_ff)
        if x is not None:
            x = x_ref + x
            finite("x_opt", x)
        return (G, R, np.zeros((N, J, n)), u_ff, x, *_outputs(pb, G, x, u_ff))
    return G, R, h, u_ff, x, y, u


def _continuous_grid(pb, horizon, G_fixed, x0, terminal):
    """G, R, h, u_ff, x, y, u of (13)-(19) on pb's grid (one exact step per sample); u_ff, y
    and u are filled by the recursions of h and x as they go (scan.Tap)."""
    N, J, n, m, _ = pb.shape
    K = -ct.solve(pb.P, ct.tr(pb.B))  # u_ff = -P^-1 B^T h (13)
    h_end = -ct.mv(ct.tr(pb.D) @ pb.S, pb.r[N - 1])  # (18)
    u_ff = np.empty((N, J, m))
    x, y, u = _trajectory_arrays(pb, x0)
    if G_fixed is not None or horizon == "infinite":
        R = None
        if G_fixed is not None:
            G = G_fixed
        else:
            R1 = ct.are(pb, check=True)
            G = ct.gain(pb, R1)
            R = R1[None]
        Ac = pb.A + pb.B @ G
        for j in range(J):
            stable_closed_loop(Ac[j], j, discrete=False)
        if terminal == "hold":  # 0 = -Ac^T h + D^T Q r(t_f), (17) at rest
            rhs = ct.mv(ct.tr(pb.D) @ pb.Q, pb.r[N - 1])
            h_end = np.linalg.solve(ct.tr(Ac), rhs[..., None])[..., 0]
        h = ct.h_constant(pb, Ac, N - 1, h_end, taps=[Tap(K, u_ff, name="u_ff")])
        if x is not None:
            ct.x_constant(pb, Ac, x0, h, N - 1, out=x, taps=[
                Tap(pb.D, y, name="y_opt"), Tap(G, u, add=u_ff, name="u_opt")])
        return G[None], R, h, u_ff, x, y, u
    R_inf = ct.are(pb, check=False)
    G = np.empty((N, J, m, n))
    # G's constant rows (a long table's largest array) written on the other core meanwhile;
    # the time-varying rows after k_lo overwrite them once both are done
    filled = None if R_inf is None else scan.in_background(
        scan.fill_rows, G, ct.gain(pb, R_inf), nbytes=G.nbytes)
    tail, k_lo, _ = ct.riccati_finite(pb, R_inf)
    if filled is not None:
        filled.result()
    G[k_lo:] = ct.gain(pb, tail)
    R = RiccatiTable(N, k_lo, tail, R_inf)
    h = np.empty((N, J, n))
    h[N - 1] = h_end
    # h from t_f back to k_lo exactly with the time-varying gain (where an axis converged
    # earlier, this is its constant gain), then every axis at once with its constant gain
    ct.time_varying_h(pb, tail, k_lo, h)
    scan.apply(K, h[k_lo:], out=u_ff[k_lo:], name="u_ff")
    if k_lo > 0:
        Ac = pb.A + pb.B @ G[0]
        ct.h_constant(pb, Ac, k_lo, h[k_lo].copy(), out=h[: k_lo + 1],
                      taps=[Tap(K, u_ff[:k_lo], name="u_ff")])
    if x is not None:
        if k_lo > 0:
            ct.x_constant(pb, Ac, x0, h, k_lo, out=x[: k_lo + 1], taps=[
                Tap(pb.D, y[:k_lo], name="y_opt"),
                Tap(G[0], u[:k_lo], add=u_ff[:k_lo], name="u_opt")])
        else:
            x[0] = x0
        ct.time_varying_x(pb, tail, k_lo, h, x)
        scan.apply(pb.D, x[k_lo:], out=y[k_lo:], name="y_opt")
        scan.apply(G[k_lo:], x[k_lo:], out=u[k_lo:], add=u_ff[k_lo:], name="u_opt")
    return G, R, h, u_ff, x, y, u


def _law(G: np.ndarray, x: np.ndarray, add: np.ndarray | None = None) -> np.ndarray:
    """G_k x_k (+ add_k) for G (1 or N, J, m, n) and x (N, J, n)."""
    return scan.apply(G[0] if G.shape[0] == 1 else G, x, add=add,
                      name="" if add is None else "u_opt")


def _discrete(pb, horizon, G_fixed, accel_ff, x_ref, reference, x_start, terminal):
    N, J, n, m, _ = pb.shape
    Ad, Bd = dt.zoh(pb.A, pb.B, pb.T)
    work = replace(pb, r=np.zeros_like(pb.r)) if accel_ff else pb
    h_N = -ct.mv(ct.tr(pb.D) @ work.S, work.r[N - 1])
    R = None
    u_ff = np.empty((N, J, m))
    if G_fixed is not None or horizon == "infinite":
        if G_fixed is not None:
            G = G_fixed
            # the discrete analogue of -P^-1 B^T h for a gain that is not LQ-optimal
            Kff = -np.linalg.solve(pb.T * pb.P, ct.tr(Bd))
        else:
            R1 = dt.dare(pb, Ad, Bd, check=True)
            G, Kff = dt.gains(pb, Ad, Bd, R1)
            R = R1[None]
        Ac = Ad + Bd @ G
        for j in range(J):
            stable_closed_loop(Ac[j], j, discrete=True)
        if terminal == "hold":  # h = Ac^T h - T D^T Q r(t_f) at rest
            rhs = -pb.T * ct.mv(ct.tr(pb.D) @ work.Q, work.r[N - 1])
            h_N = np.linalg.solve(np.eye(n) - ct.tr(Ac), rhs[..., None])[..., 0]
        # h_0..h_N, and u_ff_k = Kff h_{k+1} on the way
        hfull = dt.h_constant(work, Ac, N, h_N, taps=[Tap(Kff, u_ff, 1, name="u_ff")])
        G = G[None]
        ks = np.zeros(J, dtype=int)
    else:
        ks, G, Kff, Rf, hfull = dt.finite_sweep_closed(
            work, Ad, Bd, dt.dare(pb, Ad, Bd, check=False))
        # before lo every axis has its constant gains: one pass for all there, from h_lo
        lo = int(ks.min())
        scan.apply(Kff[lo:], hfull[lo + 1 :], out=u_ff[lo:], name="u_ff")
        if lo > 0:
            Ac = Ad + Bd @ G[0]
            dt.h_constant(work, Ac, lo, hfull[lo].copy(), out=hfull[: lo + 1],
                          taps=[Tap(Kff[0], u_ff[:lo], 1, name="u_ff")])
        R = RiccatiTable(N, lo, Rf[lo:N], Rf[0]) if lo > 0 else Rf[:N]
    h = hfull[:N]
    if accel_ff:
        u_ff = np.asarray(reference.rddot, dtype=np.float64)[:, :, None] - _law(G, x_ref)
        finite("u_ff", u_ff)
        h = np.zeros((N, J, n))
    if x_start is None:
        return G, R, h, u_ff, None, None, None
    if accel_ff:
        x = dt.simulate(Ad, Bd, G, u_ff, x_start, ks)
        return (G, R, h, u_ff, x, *_outputs(pb, G, x, u_ff))
    x, y, u = dt.trajectory(Ad, Bd, pb.D, G, u_ff, x_start, ks)
    return G, R, h, u_ff, x, y, u

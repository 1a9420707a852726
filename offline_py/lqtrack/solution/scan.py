"""Linear recursions over many samples, x_{k+1} = Phi x_k + c_k and its relatives.

Each runs as the plain recursion, one step per sample, in the compiled kernels of
lqtrack._runtime (bindings/scan.cpp): a loop over the samples and axes of the numpy arrays as
they lie in memory, with the GIL released. A backward recursion is the forward one on
reversed views (negative strides), a constant matrix one with sample stride 0. Being the
reference loop itself, a recursion run in pieces, each from the last state of the one before,
gives bit for bit the numbers of one run.

Arrays are laid out (sample, axis, ...); vectors must have their last dimension contiguous and
matrices their last two (the functions below copy the small matrices that are not).

A long recursion with constant matrices runs as two halves on two cores: the second starts
from the state that the inputs before it give from zero over enough steps for ||A^w|| <= 1e-17
(the influence of the unknown true start decays as A^w), so it agrees with the sequential run
to the last digit; below _SPLIT_MIN samples, or on one core, it is the sequential run itself.

A recursion can also fill products of its states as it makes them (Tap: u_ff = K h, y = D x,
u = G x + u_ff), read from cache instead of in a later pass over memory, and tests what it
writes for NaN and Inf: given a name, a non-finite result is a SolverError naming it.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple

import numpy as np

from lqtrack import _runtime
from lqtrack.job.validate import nonfinite


class Tap(NamedTuple):
    """out[i] = M_i x[first + i] (+ add[i]) for the rows i of out (rows, J, a), over the states
    x of a recursion: M (J, a, n) constant or (rows, J, a, n); name: see the module's note."""

    M: np.ndarray
    out: np.ndarray
    first: int = 0
    add: np.ndarray | None = None
    name: str = ""


def _checked(flags: list[bool], names: list[str]) -> None:
    for ok, name in zip(flags, names, strict=True):
        if not ok and name:
            raise nonfinite(name)


def _rows(a: np.ndarray, inner: int) -> np.ndarray:
    """a as float64 with its last `inner` dimensions one contiguous block (a view if it is)."""
    a = np.asarray(a, dtype=np.float64)
    size = 8
    for d in range(a.ndim - 1, a.ndim - 1 - inner, -1):
        if a.shape[d] > 1 and a.strides[d] != size:
            return np.ascontiguousarray(a)
        size *= a.shape[d]
    return a


def _out(out: np.ndarray | None, shape: tuple[int, ...]) -> np.ndarray:
    if out is None:
        return np.empty(shape)
    if out.shape != shape:
        raise ValueError(f"scan: out must be {shape}, got {out.shape}")
    return out


_SPLIT_MIN = 1 << 17  # samples below which one thread does it (the split costs ~0.1 ms)
_BACKGROUND_MIN = 8 << 20  # bytes below which in_background runs inline
_one_core = False  # set in processes that share the cores with their siblings (sweeps)
_WARM = 1e-17  # ||A^w||_inf at which the second half's start is exact to the last digit
_pool: ThreadPoolExecutor | None = None


def use_one_core() -> None:
    """No second thread in this process (its siblings already use the other cores)."""
    global _one_core
    _one_core = True


def _cores() -> int:
    if _one_core:
        return 1
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _warm_steps(A: np.ndarray, L: int) -> int | None:
    """The smallest power of two w <= L / 8 with ||A^w||_inf <= _WARM on every axis (A (J, n, n)
    constant), or None."""
    P, w = A, 1
    with np.errstate(over="ignore", invalid="ignore"):
        while w <= L // 8:
            if np.abs(P).sum(axis=-1).max() <= _WARM:
                return w
            P, w = P @ P, 2 * w
    return None


def _part(spec, lo: int, hi: int) -> list:
    """The taps (M, Y, first, Z) restricted to the state rows [lo, hi), in that part's rows."""
    part = []
    for M, Y, first, Z in spec:
        i0 = min(max(lo - first, 0), len(Y))
        i1 = min(max(hi - first, 0), len(Y))
        part.append((M if M.ndim == 3 else M[i0:i1], Y[i0:i1], max(first + i0 - lo, 0),
                     None if Z is None else Z[i0:i1]))
    return part


def _executor() -> ThreadPoolExecutor:
    global _pool
    if _pool is None:
        _pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="lqtrack-scan")
    return _pool


def _forget_pool() -> None:
    global _pool
    _pool = None  # a forked child has the object but not its thread


os.register_at_fork(after_in_child=_forget_pool)


class _Done:
    def __init__(self, value):
        self.value = value

    def result(self):
        return self.value


def in_background(fn, *args, nbytes: int):
    """fn(*args), a compiled call that releases the GIL and writes nbytes, on the second core
    while the caller goes on; inline on one core or when it is small (a hand-over costs tens
    of microseconds). Returns an object whose result() waits for it."""
    if nbytes >= _BACKGROUND_MIN and _cores() > 1:
        return _executor().submit(fn, *args)
    return _Done(fn(*args))


def _recur(A: np.ndarray, terms: list, out: np.ndarray, spec: list) -> list[bool]:
    """The compiled recursion on prepared arrays, split in two halves on two cores when it is
    long, constant and decays fast enough (see the module's note)."""
    L = out.shape[0] - 1
    constant = A.ndim == 3 and all(M is None or M.ndim == 3 for M, _ in terms)
    w = _warm_steps(A, L) if constant and L >= _SPLIT_MIN and _cores() > 1 else None
    if w is None:
        return _runtime.scan_recur(A, terms, out, spec)
    s = L // 2
    warm = np.zeros((w + 1, *out.shape[1:]))  # states s-w..s from zero at s-w
    _runtime.scan_recur(A, [(M, X[s - w : s]) for M, X in terms], warm, [])
    out[s] = warm[w]
    tail = _executor().submit(_runtime.scan_recur, A, [(M, X[s:]) for M, X in terms],
                              out[s:], _part(spec, s, L + 1))
    head = _runtime.scan_recur(A, [(M, X[: s - 1]) for M, X in terms], out[:s],
                               _part(spec, 0, s))
    return [a and b for a, b in zip(head, tail.result(), strict=True)]


def _run(A: np.ndarray, terms: list, x0: np.ndarray, out: np.ndarray, taps=(),
         name: str = "") -> np.ndarray:
    """out[0] = x0, out[k+1] = A_k out[k] + sum of the terms at k (see forward_terms), and the
    taps, where out may be any view whose last axis is contiguous; a view that is not goes via a
    buffer."""
    target = out
    if out.ndim and out.shape[-1] > 1 and out.strides[-1] != 8:
        out = np.empty(out.shape)
    out[0] = x0
    spec = [(_rows(t.M, 2), t.out, t.first, None if t.add is None else _rows(t.add, 1))
            for t in taps]
    flags = _recur(_rows(A, 2), [(None if M is None else _rows(M, 2), _rows(X, 1))
                                 for M, X in terms], out, spec)
    _checked(flags, [name, *(t.name for t in taps)])
    if out is not target:
        target[...] = out
    return target


def _reversed(taps, L: int) -> list[Tap]:
    """Taps over the states 0..L in the coordinates of the reversed run (state q at L - q)."""
    return [Tap(t.M if t.M.ndim == 3 else t.M[::-1], t.out[::-1], L - t.first - len(t.out) + 1,
                None if t.add is None else t.add[::-1], t.name) for t in taps]


def forward(Phi: np.ndarray, c: np.ndarray, x0: np.ndarray,
            out: np.ndarray | None = None) -> np.ndarray:
    """x_{k+1} = Phi x_k + c_k for k = 0..L-1 (Phi (J,n,n), c (L,J,n), x0 (J,n)) -> (L+1, J, n),
    written into `out` when given."""
    L, J, n = c.shape
    return _run(Phi, [(None, c)], x0, _out(out, (L + 1, J, n)))


def backward(Phi: np.ndarray, c: np.ndarray, hN: np.ndarray,
             out: np.ndarray | None = None) -> np.ndarray:
    """h_k = Phi h_{k+1} + c_k for k = L-1..0 with h_L = hN -> (L+1, J, n) (into `out`)."""
    L, J, n = c.shape
    out = _out(out, (L + 1, J, n))
    _run(Phi, [(None, c[::-1])], hN, out[::-1])
    return out


def forward_terms(Phi: np.ndarray, terms: list[tuple[np.ndarray, np.ndarray]], x0: np.ndarray,
                  out: np.ndarray | None = None, taps=(), name: str = "") -> np.ndarray:
    """x_{k+1} = Phi x_k + sum_t M_t X_t[k] for k = 0..L-1 from x0, terms (M (J, n, b),
    X (L, J, b)) -> (L+1, J, n) (into `out`): the inputs are formed inside the step, no
    (L, J, n) array of them is built. Phi and the M may also be (L, J, ., .), one per sample.
    taps: Tap products of the states x_0..x_L filled on the way; name: see the module's note.
    """
    L = terms[0][1].shape[0]
    J, n, _ = Phi.shape[-3:]
    return _run(Phi, list(terms), x0, _out(out, (L + 1, J, n)), taps, name)


def backward_terms(Phi: np.ndarray, terms: list[tuple[np.ndarray, np.ndarray]], hN: np.ndarray,
                   out: np.ndarray | None = None, taps=(), name: str = "") -> np.ndarray:
    """h_k = Phi h_{k+1} + sum_t M_t X_t[k] for k = L-1..0 from h_L = hN -> (L+1, J, n) (into
    `out`), terms (and Phi per sample), taps (over h_0..h_L) and name as for forward_terms."""
    L = terms[0][1].shape[0]
    J, n, _ = Phi.shape[-3:]
    out = _out(out, (L + 1, J, n))
    rev = [(M if M is None or M.ndim == 3 else M[::-1], X[::-1]) for M, X in terms]
    _run(Phi if Phi.ndim == 3 else Phi[::-1], rev, hN, out[::-1], _reversed(taps, L), name)
    return out


def backward_affine(Phi: np.ndarray, E1: np.ndarray, E0: np.ndarray, r: np.ndarray,
                    hN: np.ndarray, out: np.ndarray | None = None, taps=(),
                    name: str = "") -> np.ndarray:
    """h_k = Phi h_{k+1} + E1 r_{k+1} + E0 r_k, k = L-1..0, from h_L = hN, for Phi (J, n, n),
    E0, E1 (J, n, p), r (L+1, J, p) -> (L+1, J, n) (into `out`; taps and name as for
    backward_terms)."""
    return backward_terms(Phi, [(E1, r[1:]), (E0, r[:-1])], hN, out, taps, name)


def apply(M: np.ndarray, x: np.ndarray, out: np.ndarray | None = None,
          add: np.ndarray | None = None, name: str = "") -> np.ndarray:
    """Per-axis matrices applied to x (L, J, b), plus `add` (L, J, a) when given -> (L, J, a)
    (into `out`): M (J, a, b) the same for every sample, or M (L, J, a, b) one per sample;
    name: see the module's note."""
    L, J, _ = x.shape
    out = _out(out, (L, J, M.shape[-2]))
    if out.shape[-1] > 1 and out.strides[-1] != 8:
        out[...] = apply(M, x, add=add, name=name)
        return out
    ok = _runtime.scan_apply(_rows(M, 2), _rows(x, 1), out,
                             None if add is None else _rows(add, 1))
    _checked([ok], [name])
    return out


def tv_backward(A: np.ndarray, c: np.ndarray, hL: np.ndarray,
                out: np.ndarray | None = None, name: str = "") -> np.ndarray:
    """Time-varying h_i = A_i h_{i+1} + c_i, i = L-1..0, from h_L: A (L, J, n, n), c (L, J, n),
    hL (J, n) -> (L+1, J, n) (into `out`; name: see the module's note)."""
    L = c.shape[0]
    out = _out(out, (L + 1, *hL.shape))
    _run(A[::-1], [(None, c[::-1])], hL, out[::-1], name=name)
    return out


def tv_forward(A: np.ndarray, c: np.ndarray, x0: np.ndarray,
               out: np.ndarray | None = None, name: str = "") -> np.ndarray:
    """Time-varying x_{i+1} = A_i x_i + c_i, i = 0..L-1, from x_0 -> (L+1, J, n) (into `out`;
    name: see the module's note)."""
    L = c.shape[0]
    return _run(A, [(None, c)], x0, _out(out, (L + 1, *x0.shape)), name=name)


def fill_rows(out: np.ndarray, row: np.ndarray) -> None:
    """out[k] = row for every k (compiled for a C-contiguous out: a broadcast assignment of a
    few elements per row is a slow per-row loop)."""
    if out.shape[0] == 0 or not out.flags.c_contiguous or out.dtype != np.float64:
        out[...] = row
        return
    _runtime.fill_rows(out.reshape(out.shape[0], -1),
                       np.ascontiguousarray(row, dtype=np.float64).reshape(-1))

"""Constant-coefficient linear recursions x_{k+1} = Phi x_k + c_k over many samples.

A Python loop over 1e6 samples costs seconds. Two exact ways round it:

- modal (the usual case): with Phi = V diag(lam) V^-1 (balanced first, and only when V is
  well conditioned) the recursion splits into first-order recursions m_{k+1} = lam m_k + w_k,
  one per real eigenvalue or complex-conjugate pair, each run by scipy.signal.lfilter in C in
  one pass over the samples (a pair gives x through 2 Re(v m), so it is filtered once);
- blocked (defective or ill-conditioned Phi): the samples are cut into about sqrt(L) blocks of
  sqrt(L) steps, the steps inside every block run together (one vectorised step per position
  in the block), then the block ends are chained, then each block adds Phi^i times its start
  value: about 2 sqrt(L) vectorised operations instead of L scalar ones.

Both are the same recursion (no approximation), with rounding comparable to a plain loop (the
modal form at most MODAL_COND times more).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import matrix_balance


def lfilter(b: np.ndarray, a: np.ndarray, x: np.ndarray, zi: np.ndarray) -> tuple:
    """scipy.signal.lfilter, imported on first use: importing scipy.signal takes about 1.5 s,
    which every `lqtrack` command would otherwise pay at start-up."""
    from scipy.signal import lfilter as _lfilter

    return _lfilter(b, a, x, zi=zi)


BLOCK = 1024
CHUNK = 8192  # samples per chunk of the modal filters and products (about 128 kB per array)
MODAL_MIN = 256  # shorter recursions: a plain loop (setting up the modes costs ~100 us)
MODAL_COND = 1e3  # largest condition number of the balanced eigenvectors used for the modal form


def _block_diagonal(M: np.ndarray) -> np.ndarray:
    """The J decoupled (a, b) matrices as one (J a, J b) block-diagonal matrix."""
    J, a, b = M.shape
    out = np.zeros((J * a, J * b))
    for j in range(J):
        out[j * a : (j + 1) * a, j * b : (j + 1) * b] = M[j]
    return out


def forward(
    Phi: np.ndarray,
    c: np.ndarray,
    x0: np.ndarray,
    out: np.ndarray | None = None,
    carry: dict | None = None,
) -> np.ndarray:
    """x_{k+1} = Phi x_k + c_k for k = 0..L-1 (Phi (J,n,n), c (L,J,n), x0 (J,n)) -> (L+1, J, n),
    written into `out` when given (any (L+1, J, n) view whose last two axes are contiguous).

    carry: for a recursion run in pieces, a dict kept from one piece to the next; it holds the
    modal filter states at the piece's end, so that the next piece continues from them rather
    than from x0 projected onto the modes again (the pieces then give the numbers of one run).
    """
    L, J, n = c.shape
    if out is None:
        out = np.empty((L + 1, J, n))
    if J * n > 32:  # many axes: one at a time, the block-diagonal product would waste work
        for j in range(J):
            sub = None if carry is None else carry.setdefault(j, {})
            out[:, j] = forward(Phi[j : j + 1], c[:, j : j + 1], x0[j : j + 1], carry=sub)[:, 0]
        return out
    if L >= MODAL_MIN or carry is not None:
        modes = [_modes(Phi[j]) for j in range(J)]
        if all(md is not None for md in modes):
            zi = _modal(modes, c, x0, out, False, None if carry is None else carry.get("zi"))
            if carry is not None:
                carry["zi"] = zi
            return out
    flat = out.reshape(L + 1, J * n)
    if not np.may_share_memory(flat, out):  # reshape had to copy: work on a buffer
        out[...] = _forward_flat(
            _block_diagonal(Phi), c.reshape(L, J * n), x0.reshape(J * n), np.empty((L + 1, J * n))
        ).reshape(L + 1, J, n)
        return out
    _forward_flat(_block_diagonal(Phi), c.reshape(L, J * n), x0.reshape(J * n), flat)
    return out


def _forward_flat(Phi: np.ndarray, c: np.ndarray, x0: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Row-vector form x_{k+1} = x_k Phi^T + c_k with Phi (d, d), c (L, d) -> out (L+1, d)."""
    L, d = c.shape
    PhiT = Phi.T.copy()
    out[0] = x0
    if L < 256:
        for k in range(L):
            out[k + 1] = out[k] @ PhiT + c[k]
        return out
    # short blocks keep the strided steps below cache-friendly; the chain of block ends is
    # the same kind of recursion (with Phi^B), solved by the same function
    B = min(BLOCK, math.isqrt(L))
    nb = L // B
    M = nb * B  # samples in whole blocks; the tail is a plain loop
    # block q holds samples qB..qB+B-1; z[q, i] is the state i steps into block q from a zero
    # start, computed in place in the output with all blocks advancing together
    z = out[:M].reshape(nb, B, d)
    cb = c[:M].reshape(nb, B, d)
    z[:, 0] = 0.0
    for i in range(B - 1):
        np.add(z[:, i] @ PhiT, cb[:, i], out=z[:, i + 1])
    z_end = z[:, B - 1] @ PhiT + cb[:, B - 1]
    # powers Phi^0..Phi^B
    pw = np.empty((B + 1, d, d))
    pw[0] = np.eye(d)
    for i in range(B):
        pw[i + 1] = Phi @ pw[i]
    # block start values X_q = x[q B]: X_{q+1} = Phi^B X_q + z_end[q], the same recursion
    X = _forward_flat(pw[B], z_end, x0, np.empty((nb + 1, d)))
    # x[q B + i] = Phi^i X_q + z[q, i]: one product, in the output's own layout
    PW = pw[:B].transpose(2, 0, 1).reshape(d, B * d)  # PW[b, i d + a] = (Phi^i)[a, b]
    z += (X[:nb] @ PW).reshape(nb, B, d)
    out[M] = X[nb]
    for k in range(M, L):
        out[k + 1] = out[k] @ PhiT + c[k]
    return out


def backward(
    Phi: np.ndarray,
    c: np.ndarray,
    hN: np.ndarray,
    out: np.ndarray | None = None,
    carry: dict | None = None,
) -> np.ndarray:
    """h_k = Phi h_{k+1} + c_k for k = L-1..0 with h_L = hN -> (L+1, J, n) (into `out`);
    carry as for forward, the pieces taken from the end."""
    rev = None if out is None else out[::-1]
    return forward(Phi, c[::-1], hN, rev, carry)[::-1]


def _modes(Phi: np.ndarray) -> list[tuple[complex, np.ndarray, np.ndarray]] | None:
    """Phi's modes (lam, Win (n, 1 or 2), Wout (1 or 2, n)), one per real eigenvalue or
    conjugate pair: the mode input is c Win (a pair: the real and imaginary part of w_i c) and
    its contribution to x is m Wout (a pair: 2 Re(v_i m) from m as [Re, Im]). None when Phi is
    not safely diagonalisable (then the blocked scan is used)."""
    n = Phi.shape[0]
    # balancing by powers of 2 (exact) removes the eigenvector ill-conditioning that comes
    # only from the scaling of the states (e.g. a fast loop's position against velocity)
    Pb, (scale, _) = matrix_balance(Phi, permute=False, separate=True)
    lam, Vb = np.linalg.eig(Pb)
    if not np.all(np.isfinite(lam)) or np.linalg.cond(Vb) > MODAL_COND:
        return None
    Wb = np.linalg.inv(Vb)
    V = scale[:, None] * Vb  # Phi = V diag(lam) V^-1 with V = D Vb
    W = Wb / scale[None, :]
    modes = []
    i = 0
    while i < n:
        if lam[i].imag == 0.0:
            modes.append((lam[i].real, W[i].real[:, None], V[:, i].real[None, :]))
            i += 1
            continue
        if i + 1 >= n or lam[i + 1] != np.conj(lam[i]):
            return None
        win = np.stack([W[i].real, W[i].imag], 1)
        wout = np.stack([2.0 * V[:, i].real, -2.0 * V[:, i].imag])
        modes.append((lam[i], win, wout))
        i += 2
    return modes


def fill_rows(out: np.ndarray, row: np.ndarray) -> None:
    """out[k] = row for every k, for a C-contiguous out by doubling contiguous copies (a
    broadcast assignment of a few elements per row is a slow per-row loop)."""
    if out.shape[0] == 0 or not out.flags.c_contiguous:
        out[...] = row
        return
    flat = out.reshape(out.shape[0], -1)
    flat[0] = np.ravel(row)
    k = 1
    while k < flat.shape[0]:
        step = min(k, flat.shape[0] - k)
        flat[k : k + step] = flat[:step]
        k += step


def _chunk(width: int) -> int:
    """Samples per chunk: the chunk's arrays stay in cache and every (chunk, a) @ (a, b)
    product stays below OpenBLAS's threading threshold (its threads spin on a loaded machine:
    20 times the CPU time)."""
    return max(256, min(CHUNK, 2**15 // max(1, width)))


def _run_modes(modes, L: int, feed, nums, zis, dest) -> list:
    """Every axis's and mode's first-order filter m_{s+1} = lam m_s + w_s over the filter
    steps s = 0..L-1, chunk by chunk (lfilter's state zi carries over exactly), all axes of a
    chunk together so that its rows of the (L, J, n) arrays are written while in cache.

    modes[j]: axis j's modes; feed(lo, hi, j, i): the filter input of mode i of axis j on
    steps lo..hi-1; nums[j][i]: its numerator taps; zis[j][i]: its initial state.
    dest(lo, hi, j): the (hi-lo, n) view that receives axis j's states, sum over the modes of
    m Wout (one small product per chunk and axis, written straight into the view).
    Returns the filter states after the last step (zis of a continuation).
    """
    W = [np.vstack([wout for _, _, wout in md]) for md in modes]  # (n, n) per axis
    n = W[0].shape[0]
    C = _chunk(n * n)
    S = np.empty((C, n))
    zis = [list(z) for z in zis]
    dens = [[np.array([1.0, -lam]) for lam, _, _ in md] for md in modes]
    for lo in range(0, L, C):
        hi = min(L, lo + C)
        Sc = S[: hi - lo]
        for j, md in enumerate(modes):
            col = 0
            for i, (_, win, _) in enumerate(md):
                q = win.shape[1]
                y, zis[j][i] = lfilter(nums[j][i], dens[j][i], feed(lo, hi, j, i), zis[j][i])
                y = y.view(np.float64).reshape(hi - lo, q)
                if q == n:  # one mode (a pair of a 2-state axis): no copy
                    Sc = y
                else:
                    Sc[:, col : col + q] = y
                col += q
            np.matmul(Sc, W[j], out=dest(lo, hi, j))
            Sc = S[: hi - lo]
    return zis


def _coef(v: np.ndarray, pair: bool):
    """A mode's input weight from v = row @ win: complex for a pair ([Re, Im]), else real."""
    return v.view(np.complex128)[0] if pair else v[0]


def _start(modes, x0: np.ndarray) -> list[np.ndarray]:
    """lfilter's initial states lam m_0 of the modes for the start value x0."""
    return [np.array([lam * _coef(x0 @ win, win.shape[1] == 2)]) for lam, win, _ in modes]


def _dest(out: np.ndarray, L: int, backward: bool):
    """Where the states of filter steps lo..hi-1 of axis j go in out (L+1, J, n): forwards
    x_{lo+1}..x_{hi}, backwards h_{L-1-lo}..h_{L-hi} (a view with negative stride)."""
    if backward:
        return lambda lo, hi, j: out[L - hi : L - lo, j][::-1]
    return lambda lo, hi, j: out[lo + 1 : hi + 1, j]


def _modal(modes, c: np.ndarray, x0: np.ndarray, out: np.ndarray, backward: bool,
           zi: list | None = None) -> list:
    """All axes: x_{k+1} = Phi x_k + c_k from x_0 = x0 (or backwards, h_k = Phi h_{k+1} + c_k
    from h_L = x0), c (L, J, n), into out (L+1, J, n), mode by mode, in chunks; zi: the mode
    states to start from instead of x0's (a continuation). Returns the final states."""
    L = c.shape[0]
    out[L if backward else 0] = x0
    cs = c[::-1] if backward else c

    def feed(lo, hi, j, i):
        win = modes[j][i][1]
        w = cs[lo:hi, j] @ win  # (C, 1 or 2) real: [Re, Im] of a pair's input
        return w.view(np.complex128)[:, 0] if win.shape[1] == 2 else w[:, 0]

    nums = [[np.ones(1)] * len(md) for md in modes]
    zis = zi if zi is not None else [_start(md, x0[j]) for j, md in enumerate(modes)]
    return _run_modes(modes, L, feed, nums, zis, _dest(out, L, backward))


def forward_terms(
    Phi: np.ndarray,
    terms: list[tuple[np.ndarray, np.ndarray]],
    x0: np.ndarray,
    out: np.ndarray | None = None,
    carry: dict | None = None,
) -> np.ndarray:
    """x_{k+1} = Phi x_k + sum_t M_t X_t[k] for k = 0..L-1 from x0, terms (M (J, n, b),
    X (L, J, b)) -> (L+1, J, n) (into `out`); carry as for forward.

    The modal form builds each mode's input straight from the X_t, chunk by chunk, instead
    of first forming the (L, J, n) array of c_k.
    """
    L = terms[0][1].shape[0]
    J, n, _ = Phi.shape
    use = L >= MODAL_MIN or carry is not None
    modes = [_modes(Phi[j]) for j in range(J)] if use else None
    if modes is None or any(md is None for md in modes):
        c = apply(*terms[0])
        for M, X in terms[1:]:
            c += apply(M, X)
        return forward(Phi, c, x0, out, carry)
    if out is None:
        out = np.empty((L + 1, J, n))
    out[0] = x0
    # per axis, mode and term: the (b, 1 or 2) weights of X_t[k] in the mode input
    wts = [[[M[j].T @ win for M, _ in terms] for _, win, _ in modes[j]] for j in range(J)]
    Xs = [X for _, X in terms]

    def feed(lo, hi, j, i):
        wt = wts[j][i]
        w = Xs[0][lo:hi, j] @ wt[0]
        for t in range(1, len(Xs)):
            w += Xs[t][lo:hi, j] @ wt[t]
        return w.view(np.complex128)[:, 0] if w.shape[1] == 2 else w[:, 0]

    nums = [[np.ones(1)] * len(md) for md in modes]
    zis = [_start(md, x0[j]) for j, md in enumerate(modes)]
    if carry is not None and "zi" in carry:
        zis = carry["zi"]
    zf = _run_modes(modes, L, feed, nums, zis, _dest(out, L, False))
    if carry is not None:
        carry["zi"] = zf
    return out


def backward_affine(
    Phi: np.ndarray,
    E1: np.ndarray,
    E0: np.ndarray,
    r: np.ndarray,
    hN: np.ndarray,
    out: np.ndarray | None = None,
    carry: dict | None = None,
) -> np.ndarray:
    """h_k = Phi h_{k+1} + E1 r_{k+1} + E0 r_k, k = L-1..0, from h_L = hN, for Phi (J, n, n),
    E0, E1 (J, n, p), r (L+1, J, p) -> (L+1, J, n) (into `out`); carry as for backward.

    With one input per axis (p = 1) the modal form takes r itself as the filter input, the
    two taps E1, E0 as the numerator: no (L, J, n) array of c_k is built.
    """
    L = r.shape[0] - 1
    J, n, p = E1.shape
    use = (L >= MODAL_MIN or carry is not None) and p == 1
    modes = [_modes(Phi[j]) for j in range(J)] if use else None
    if modes is None or any(md is None for md in modes):
        c = apply(E1, r[1:])
        c += apply(E0, r[:-1])
        return backward(Phi, c, hN, out, carry)
    if out is None:
        out = np.empty((L + 1, J, n))
    out[L] = hN
    rho = r[L - 1 :: -1, :, 0] if L > 0 else r[:0, :, 0]  # r_{L-1} .. r_0
    nums = [[] for _ in range(J)]
    zis = [[] for _ in range(J)]
    for j in range(J):
        for lam, win, _ in modes[j]:
            pair = win.shape[1] == 2
            alpha = _coef(E1[j, :, 0] @ win, pair)  # mode input w_k = alpha r_{k+1} + beta r_k
            beta = _coef(E0[j, :, 0] @ win, pair)
            mL = _coef(hN[j] @ win, pair)
            # in reversed time s = L-1-k: y_s = lam y_{s-1} + beta rho_s + alpha rho_{s-1}
            # with rho_s = r_{L-1-s}; the first step's alpha r_L + lam m_L enters through zi
            nums[j].append(np.array([beta, alpha]))
            zis[j].append(np.array([alpha * r[L, j, 0] + lam * mL]))
    if carry is not None and "zi" in carry:
        zis = carry["zi"]
    zf = _run_modes(modes, L, lambda lo, hi, j, i: rho[lo:hi, j], nums, zis, _dest(out, L, True))
    if carry is not None:
        carry["zi"] = zf
    return out


def apply(M: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Per-axis constant matrices M (J, a, b) applied to x (L, J, b) -> (L, J, a).

    Chunk by chunk, all axes in one small product with the block-diagonal matrix of the M_j^T
    (the zero blocks add exact zeros): einsum's generic loop is slow for these few columns,
    and one (L, J b) @ (J b, J a) gemm goes to OpenBLAS threads that spin on a loaded
    machine (20 times the CPU time).
    """
    L, J, b = x.shape
    a = M.shape[1]
    out = np.empty((L, J, a))
    if J * max(a, b) > 32:  # many axes: one at a time, the zero blocks would dominate
        for j in range(J):
            out[:, j] = apply(M[j : j + 1], x[:, j : j + 1])[:, 0]
        return out
    Mb = _block_diagonal(np.swapaxes(M, 1, 2))
    xf = x.reshape(L, J * b)  # a copy only if x's axes cannot be merged
    of = out.reshape(L, J * a)
    C = _chunk(J * b * J * a)
    for lo in range(0, L, C):
        np.matmul(xf[lo : lo + C], Mb, out=of[lo : lo + C])
    return out


def tv_backward(A: np.ndarray, c: np.ndarray, hL: np.ndarray) -> np.ndarray:
    """Time-varying h_i = A_i h_{i+1} + c_i, i = L-1..0, from h_L: A (L, J, n, n), c (L, J, n),
    hL (J, n) -> (L+1, J, n).

    Recursive doubling (log2 L batched steps instead of L Python iterations): after the step
    with offset d, map i takes h_{i+2d} (or h_L) to h_i; composing affine maps is exact
    algebra, and the maps are products of the same contracting steps as the plain loop.
    """
    L = c.shape[0]
    A = A.copy()
    c = c.copy()
    d = 1
    while d < L:
        # right-hand sides are evaluated from the old values before the in-place update
        c[: L - d] += np.matmul(A[: L - d], c[d:, ..., None])[..., 0]
        A[: L - d] = np.matmul(A[: L - d], A[d:])
        d *= 2
    out = np.empty((L + 1, *hL.shape))
    out[:L] = np.matmul(A, hL[..., None])[..., 0] + c
    out[L] = hL
    return out


def tv_forward(A: np.ndarray, c: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """Time-varying x_{i+1} = A_i x_i + c_i, i = 0..L-1, from x_0 -> (L+1, J, n): the backward
    recursion on the reversed samples."""
    return tv_backward(A[::-1], c[::-1], x0)[::-1]

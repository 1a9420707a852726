"""The compiled recursion kernels (bindings/scan.cpp, through lqtrack.solution.scan) against a
plain numpy loop of one step per sample, for n = 1..8 (the unrolled sizes) and beyond, J = 1..6
axes: forward, backward, the affine backward of the adjoint, input terms, time-varying
matrices and the per-axis product; and a recursion run in pieces, each from the last state of
the one before, bit for bit equal to one run."""

from itertools import pairwise

import numpy as np
import pytest

from lqtrack.solution import scan

L = 300  # more than two of the kernel's blocks of inputs, with a partial last block
RTOL = 1e-13


def _stable(rng, shape, n):
    Phi = rng.normal(size=(*shape, n, n))
    return Phi / (1.05 * np.abs(np.linalg.eigvals(Phi)).max(axis=-1)[..., None, None])


def _loop(A_at, u_at, x0, steps):
    """x_{k+1} = A_at(k)[j] x_k[j] + u_at(k)[j], one numpy step per sample and axis."""
    x = np.empty((steps + 1, *x0.shape))
    x[0] = x0
    for k in range(steps):
        A, u = A_at(k), u_at(k)
        for j in range(x0.shape[0]):
            x[k + 1, j] = A[j] @ x[k, j] + u[j]
    return x


def _close(got, ref):
    np.testing.assert_allclose(got, ref, rtol=0, atol=RTOL * np.abs(ref).max())


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6, 7, 8, 9])
@pytest.mark.parametrize("J", [1, 2, 6])
def test_constant_recursions_equal_the_loop(J, n):
    rng = np.random.default_rng(100 * J + n)
    Phi = _stable(rng, (J,), n)
    c = rng.normal(size=(L, J, n))
    x0 = rng.normal(size=(J, n))
    _close(scan.forward(Phi, c, x0), _loop(lambda k: Phi, lambda k: c[k], x0, L))
    back = _loop(lambda k: Phi, lambda k: c[L - 1 - k], x0, L)[::-1]
    _close(scan.backward(Phi, c, x0), back)
    # the adjoint's form, h_k = Phi h_{k+1} + E1 r_{k+1} + E0 r_k, with p = 2 outputs
    E1, E0 = rng.normal(size=(J, n, 2)), rng.normal(size=(J, n, 2))
    r = np.cumsum(rng.normal(size=(L + 1, J, 2)), axis=0)
    ref = _loop(lambda k: Phi, lambda k: np.einsum("jab,jb->ja", E1, r[L - k])
                + np.einsum("jab,jb->ja", E0, r[L - 1 - k]), x0, L)[::-1]
    _close(scan.backward_affine(Phi, E1, E0, r, x0), ref)
    # forwards with several input terms of different widths
    F1, F2 = rng.normal(size=(J, n, n)), rng.normal(size=(J, n, 1))
    X1, X2 = rng.normal(size=(L, J, n)), rng.normal(size=(L, J, 1))
    ref = _loop(lambda k: Phi, lambda k: np.einsum("jab,jb->ja", F1, X1[k])
                + np.einsum("jab,jb->ja", F2, X2[k]), x0, L)
    _close(scan.forward_terms(Phi, [(F1, X1), (F2, X2)], x0), ref)
    M = rng.normal(size=(J, 3, n))
    x = ref
    _close(scan.apply(M, x), np.einsum("jab,kjb->kja", M, x))


@pytest.mark.parametrize("n", [1, 2, 5, 8, 9])
@pytest.mark.parametrize("J", [1, 3, 6])
def test_time_varying_recursions_equal_the_loop(J, n):
    rng = np.random.default_rng(1000 + 10 * J + n)
    A = _stable(rng, (L, J), n)
    c = rng.normal(size=(L, J, n))
    x0 = rng.normal(size=(J, n))
    _close(scan.tv_forward(A, c, x0), _loop(lambda k: A[k], lambda k: c[k], x0, L))
    ref = _loop(lambda k: A[L - 1 - k], lambda k: c[L - 1 - k], x0, L)[::-1]
    _close(scan.tv_backward(A, c, x0), ref)
    # per-sample matrices in a product and in an input term
    M = rng.normal(size=(L, J, 2, n))
    _close(scan.apply(M, c), np.einsum("kjab,kjb->kja", M, c))
    B = rng.normal(size=(J, n, 1))
    u = rng.normal(size=(L, J, 1))
    ref = _loop(lambda k: A[k], lambda k: np.einsum("jab,jb->ja", B, u[k]), x0, L)
    _close(scan.forward_terms(A, [(B, u)], x0), ref)


def test_views_with_strides_and_a_buffered_output():
    """Inputs that are views (reversed, every other axis, broadcast) are read in place; an
    output whose last axis is not contiguous is written through a buffer."""
    rng = np.random.default_rng(3)
    J, n = 4, 3
    Phi = _stable(rng, (J,), n)
    c_big = rng.normal(size=(L, 2 * J, n))
    c = c_big[:, ::2]
    x0 = rng.normal(size=(J, n))
    ref = _loop(lambda k: Phi, lambda k: c[k], x0, L)
    _close(scan.forward(Phi, c[::-1][::-1], x0), ref)
    out = np.empty((L + 1, J, 2 * n))[:, :, ::2]
    scan.forward(Phi, c, x0, out=out)
    _close(out, ref)
    A = np.broadcast_to(Phi, (L, J, n, n))
    _close(scan.tv_forward(A, c, x0), ref)


@pytest.mark.parametrize("n", [2, 4, 9])
def test_pieces_from_the_last_state_are_bit_identical_to_one_run(n):
    rng = np.random.default_rng(n)
    J, N = 3, 1000
    Phi = _stable(rng, (J,), n)
    E1, E0 = rng.normal(size=(J, n, 1)), rng.normal(size=(J, n, 1))
    r = np.cumsum(rng.normal(size=(N + 1, J, 1)), axis=0)
    hN = rng.normal(size=(J, n))
    whole = scan.backward_affine(Phi, E1, E0, r, hN)
    pieces = np.empty_like(whole)
    pieces[N] = hN
    cuts = [N, 777, 500, 129, 128, 1, 0]  # pieces of 223, 277, 371, 1, 127, 1 samples
    for hi, lo in pairwise(cuts):
        scan.backward_affine(Phi, E1, E0, r[lo : hi + 1], pieces[hi].copy(),
                             out=pieces[lo : hi + 1])
    assert np.array_equal(pieces, whole)
    F = rng.normal(size=(J, n, n))
    x0 = rng.normal(size=(J, n))
    whole = scan.forward_terms(Phi, [(F, whole[:N])], x0)
    xs = [x0[None]]
    for lo, hi in pairwise(cuts[::-1]):
        xs.append(scan.forward_terms(Phi, [(F, pieces[lo:hi])], xs[-1][-1])[1:])
    assert np.array_equal(np.concatenate(xs), whole)


@pytest.mark.parametrize("n", [1, 2, 5, 9])
@pytest.mark.parametrize("J", [1, 4])
def test_taps_fill_the_products_of_the_states_on_the_way(J, n):
    """Taps (u_ff = K h, y = D x, u = G x + u_ff; constant or one matrix per sample, from row 0
    or 1) equal the products of the finished states, forwards and backwards."""
    rng = np.random.default_rng(50 + 10 * J + n)
    Phi = _stable(rng, (J,), n)
    c = rng.normal(size=(L, J, n))
    x0 = rng.normal(size=(J, n))
    K, G = rng.normal(size=(J, 1, n)), rng.normal(size=(L, J, 3, n))
    z = rng.normal(size=(L, J, 3))
    for run in (scan.forward_terms, scan.backward_terms):
        y1, y2 = np.empty((L, J, 1)), np.empty((L, J, 3))
        x = run(Phi, [(None, c)], x0, taps=[scan.Tap(K, y1, 1), scan.Tap(G, y2, 0, z)])
        _close(y1, np.einsum("jab,kjb->kja", K, x[1:]))
        _close(y2, np.einsum("kjab,kjb->kja", G, x[:L]) + z)
    _close(scan.apply(G, c, add=z), np.einsum("kjab,kjb->kja", G, c) + z)


def test_non_finite_results_are_named():
    """A recursion, a tap or a product that writes NaN or Inf raises a SolverError naming it;
    without a name nothing is raised (the caller checks)."""
    from lqtrack.errors import SolverError

    J, n = 2, 2
    Phi = np.broadcast_to(2.0 * np.eye(n), (J, n, n)).copy()  # doubles every step: overflows
    c = np.zeros((L, J, n))
    x0 = np.full((J, n), 1e300)
    with pytest.raises(SolverError, match="non-finite x_opt"):
        scan.forward_terms(Phi, [(None, c)], x0, name="x_opt")
    scan.forward_terms(Phi, [(None, c)], x0)
    ok = np.ones((J, n))
    big = np.full((J, 1, n), 1e308)
    with pytest.raises(SolverError, match="non-finite u_ff"):
        scan.forward_terms(0.5 * Phi, [(None, c)], ok,
                           taps=[scan.Tap(big, np.empty((L + 1, J, 1)), name="u_ff")])
    with pytest.raises(SolverError, match="non-finite y_opt"):
        scan.apply(big, np.full((L, J, n), 1e10), name="y_opt")


def test_fill_rows_repeats_one_row():
    for size in (1, 2, 8, 9, 20):
        out = np.empty((1000, size))
        row = np.arange(size, dtype=float) + 0.5
        scan.fill_rows(out, row)
        assert np.array_equal(out, np.broadcast_to(row, out.shape))


@pytest.mark.parametrize("J", [1, 3])
def test_a_long_recursion_in_two_halves_agrees_with_one_pass(J, monkeypatch):
    """Above scan._SPLIT_MIN samples a constant, decaying recursion runs as two halves on two
    cores, the second warmed up from zero (see lqtrack.solution.scan): forwards and backwards,
    with taps, it agrees with the one sequential pass to the last digits; one that decays too
    slowly for the warm-up is the sequential pass itself, bit for bit."""
    rng = np.random.default_rng(7 + J)
    n, L = 2, scan._SPLIT_MIN + 999
    Phi = _stable(rng, (J,), n) * 0.9
    F = rng.normal(size=(J, n, 1))
    X = rng.normal(size=(L, J, 1))
    K = rng.normal(size=(J, 1, n))
    x0 = rng.normal(size=(J, n))
    monkeypatch.setattr(scan, "_cores", lambda: 2)
    assert scan._warm_steps(Phi, L) is not None

    def runs(Phi):
        out = {}
        for split in (True, False):
            monkeypatch.setattr(scan, "_SPLIT_MIN", 1 << 17 if split else L + 1)
            got = []
            for run in (scan.forward_terms, scan.backward_terms):
                y = np.empty((L, J, 1))
                got += [run(Phi, [(F, X)], x0, taps=[scan.Tap(K, y, 1, name="u_ff")]), y]
            out[split] = got
        return out

    out = runs(Phi)
    for a, b in zip(out[True], out[False], strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-15 * np.abs(b).max())
    slow = np.broadcast_to(np.diag([0.99999, 0.9999]), (J, n, n)).copy()
    assert scan._warm_steps(slow, L) is None
    out = runs(slow)
    for a, b in zip(out[True], out[False], strict=True):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("n", [1, 2, 3, 8])
@pytest.mark.parametrize("J", [1, 3])
def test_the_fused_pass_is_the_blocked_pass_bit_for_bit(J, n):
    """The solver's constant recursions (E1 r_k+1 + E0 r_k; F_h h_k + F_0 r_k + F_1 r_k+1; one
    width-1 input; an input added as it is) with up to two one-row taps take the fused pass; a
    third tap sends the same recursion through the blocked pass: the same numbers, bit for bit."""
    rng = np.random.default_rng(300 + 10 * J + n)
    Phi = _stable(rng, (J,), n)
    r = rng.normal(size=(L + 1, J, 1))
    h = rng.normal(size=(L, J, n))
    E0, E1, Fh = (rng.normal(size=(J, n, b)) for b in (1, 1, n))
    D, G = rng.normal(size=(J, 1, n)), rng.normal(size=(J, 1, n))
    z = rng.normal(size=(L + 1, J, 1))
    x0 = rng.normal(size=(J, n))
    for terms in ([(E1, r[1:]), (E0, r[:-1])], [(Fh, h), (E0, r[:-1]), (E1, r[1:])],
                  [(E0, r[:-1])], [(None, h)]):
        runs = []
        for extra in (0, 1):
            y, u = np.empty((L + 1, J, 1)), np.empty((L, J, 1))
            taps = [scan.Tap(D, y), scan.Tap(G, u, 1, z[1:])]
            taps += [scan.Tap(D, np.empty((L + 1, J, 1)))] * extra
            runs.append((scan.forward_terms(Phi, terms, x0, taps=taps), y, u))
        for a, b in zip(*runs, strict=True):
            assert np.array_equal(a, b)
        u_in = sum((X if M is None else np.einsum("jab,kjb->kja", M, X)) for M, X in terms)
        _close(runs[0][0], _loop(lambda k: Phi, lambda k, u_in=u_in: u_in[k], x0, L))

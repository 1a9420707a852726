"""lqtrack.solve against independent numbers: the paper's closed forms and scipy's integrators."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.signal import cont2discrete

import lqtrack
from lqtrack.errors import InputError, SolverError
from lqtrack.model import plants
from lqtrack.model import references as refs


def test_double_integrator_steady_gains_match_section_4():
    """g1 = -sqrt(q/p) = -100, g2 = -sqrt(2 sqrt(q/p)) (§4) for q = 1e4, p = 1."""
    ref = refs.samples(np.zeros(10), 0.01)
    sol = lqtrack.solve(plants.double_integrator(), ref, Q=1e4, P=1.0, horizon="infinite")
    assert sol.G.shape == (1, 1, 1, 2)
    g1, g2 = sol.G[0, 0, 0]
    assert abs(g1 - (-100.0)) <= 1e-12 * 100.0
    assert abs(g2 - (-np.sqrt(200.0))) <= 1e-12 * np.sqrt(200.0)


def test_finite_horizon_gains_solve_28_to_32_and_converge():
    """G(t) from the scalar Riccati equations (28)-(30), boundary (31)-(32), integrated by
    scipy backwards from t_f; away from t_f it converges to the steady gains."""
    q, p, s = 1e4, 1.0, 30.0
    T, N = 0.01, 201
    ref = refs.samples(np.zeros(N), T)
    sol = lqtrack.solve(plants.double_integrator(), ref, Q=q, P=p, S=s, horizon="finite")
    assert sol.G.shape == (N, 1, 1, 2)
    tf = (N - 1) * T

    def rhs(t, y):
        r11, r12, r22 = y
        return [r12**2 / p - q, -r11 + r12 * r22 / p, -2 * r12 + r22**2 / p]

    t_eval = ref.t[::-1]
    ivp = solve_ivp(
        rhs, (tf, 0.0), [s, 0.0, 0.0], method="DOP853", t_eval=t_eval, rtol=1e-13, atol=1e-10
    )
    r12, r22 = ivp.y[1][::-1], ivp.y[2][::-1]
    g1, g2 = -r12 / p, -r22 / p  # (26)-(27)
    np.testing.assert_allclose(sol.G[:, 0, 0, 0], g1, rtol=0, atol=1e-9 * 100)
    np.testing.assert_allclose(sol.G[:, 0, 0, 1], g2, rtol=0, atol=1e-9 * 15)
    assert np.all(sol.G[-1, 0, 0] == 0.0)  # (32): r12 = r22 = 0 at t_f
    assert sol.R[-1, 0, 0, 0] == s  # (31)
    np.testing.assert_allclose(sol.G[0, 0, 0], [-100.0, -np.sqrt(200.0)], rtol=1e-12)


def _sum_closed_form_42(r, T, K, Kp):
    """h1 of (42)-(43) for r linear between samples: h(t_k) = -Kp^2 sum_i e^{-a(t_i - t_k)}
    int_0^T e^{-a u} (r_i + beta_i u) du with a = K Kp, evaluated segment by segment."""
    a = K * Kp
    N = r.size
    beta = np.diff(r) / T
    c0 = -np.expm1(-a * T) / a  # int_0^T e^{-au} du
    c1 = (-np.expm1(-a * T) - a * T * np.exp(-a * T)) / a**2  # int_0^T u e^{-au} du
    seg = r[:-1] * c0 + beta * c1
    h = np.zeros(N)
    for k in range(N - 1):
        w = np.exp(-a * T * np.arange(N - 1 - k))
        h[k] = -(Kp**2) * np.sum(w * seg[k:])
    return h


def test_single_integrator_gain_and_h_match_41_to_43():
    K, Kp, T = 1.7, 18.5, 0.01
    rng = np.random.default_rng(1)
    r = np.cumsum(rng.normal(scale=0.01, size=300))
    sol = lqtrack.solve(
        plants.single_integrator(K), refs.samples(r, T), Q=Kp**2, P=1.0, horizon="infinite"
    )
    assert abs(sol.G[0, 0, 0, 0] + Kp) <= 1e-12 * Kp  # v = -Kp z1 ... (41)
    h = _sum_closed_form_42(r, T, K, Kp)
    scale = np.abs(h).max()
    np.testing.assert_allclose(sol.h[:, 0, 0], h, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(sol.u_ff[:, 0, 0], -K * sol.h[:, 0, 0], rtol=1e-15, atol=0)


@pytest.mark.parametrize("method", ["continuous", "discrete"])
def test_ramp_gives_the_velocity_feedforward_46(method):
    """Away from t_f the LQ feedforward of the single integrator on r = v t is Kp r + v / K,
    i.e. exactly P feedback plus velocity feedforward (46). In discrete time the same holds
    for the ZOH model with its own steady gain: the identity is checked via the steady
    tracking error e = 0 of the predicted trajectory."""
    K, Kp, T, v = 1.3, 18.5, 0.01, 0.5
    t = np.arange(3000) * T
    sol = lqtrack.solve(
        plants.single_integrator(K),
        refs.samples(v * t, T),
        Q=Kp**2,
        P=1.0,
        horizon="infinite",
        method=method,
    )
    k = slice(1000, 2000)
    if method == "continuous":
        np.testing.assert_allclose(sol.u_ff[k, 0, 0], Kp * v * t[k] + v / K, rtol=1e-9)
    else:
        g = sol.G[0, 0, 0, 0]
        # with u = g z + u_ff and z = r exactly, the ZOH plant needs u = v / K, so u_ff = v/K - g r
        np.testing.assert_allclose(sol.u_ff[k, 0, 0], v / K - g * v * t[k], rtol=1e-9)


def test_hydraulic_fixed_feedback_ramp_gives_velocity_feedforward():
    """§6 second implementation: h from the adjoint of (7)-(9) under u = -Kp z1; on a ramp the
    feedforward tends to Kp r + v / K (closed-loop DC gain 1 / Kp)."""
    Kp, K, v, T = 18.5, 0.8, 0.5, 0.01
    t = np.arange(4000) * T
    sol = lqtrack.solve(
        plants.hydraulic(60.0, 0.3, K),
        refs.samples(v * t, T),
        Q=Kp**2,
        P=1.0,
        feedback=[[-Kp, 0.0, 0.0]],
    )
    assert sol.G.shape == (1, 1, 1, 3) and sol.feedback
    k = slice(1000, 3000)
    np.testing.assert_allclose(sol.u_ff[k, 0, 0], Kp * v * t[k] + v / K, rtol=1e-9)
    # the predicted trajectory tracks the ramp without error there (y = r)
    np.testing.assert_allclose(sol.y_opt[k, 0, 0], v * t[k], rtol=0, atol=1e-9)


def _ivp_solution(A, B, D, Q, P, S, r, T, x0):
    """(15)-(19) integrated by scipy interval by interval (r linear on each), DOP853 at
    rtol = atol = 1e-12 scaled: R and h backwards, then x forwards with their dense output."""
    n = A.shape[0]
    N = r.size
    Pi = np.linalg.inv(P)
    Qt = D.T @ Q @ D

    def back(t, y, rk, beta, tk):
        R = y[: n * n].reshape(n, n)
        h = y[n * n :]
        rt = rk + beta * (t - tk)
        dR = -R @ A - A.T @ R + R @ B @ Pi @ B.T @ R - Qt  # (15)
        G = -Pi @ B.T @ R
        dh = -(A + B @ G).T @ h + (D.T @ Q).ravel() * rt  # (17)
        return np.concatenate([dR.ravel(), dh])

    y = np.concatenate([(D.T @ S @ D).ravel(), (-D.T @ S).ravel() * r[-1]])  # (16), (18)
    Rs, hs, dense = [None] * N, [None] * N, [None] * (N - 1)
    Rs[-1], hs[-1] = y[: n * n].reshape(n, n), y[n * n :]
    for k in range(N - 2, -1, -1):
        beta = (r[k + 1] - r[k]) / T
        tk = k * T
        sc = np.abs(y).max() + 1.0
        sol = solve_ivp(
            back,
            ((k + 1) * T, tk),
            y,
            method="DOP853",
            rtol=1e-12,
            atol=1e-12 * sc,
            args=(r[k], beta, tk),
            dense_output=True,
        )
        y = sol.y[:, -1]
        dense[k] = sol.sol
        Rs[k], hs[k] = y[: n * n].reshape(n, n), y[n * n :]

    def fwd(t, x, k):
        yk = dense[k](t)
        R = yk[: n * n].reshape(n, n)
        h = yk[n * n :]
        return (A - B @ Pi @ B.T @ R) @ x - B @ Pi @ B.T @ h  # (19)

    xs = [x0]
    x = x0
    for k in range(N - 1):
        sol = solve_ivp(
            fwd,
            (k * T, (k + 1) * T),
            x,
            method="DOP853",
            rtol=1e-12,
            atol=1e-12 * (np.abs(x).max() + 1.0),
            args=(k,),
        )
        x = sol.y[:, -1]
        xs.append(x)
    return np.array(Rs), np.array(hs), np.array(xs)


def test_finite_horizon_with_S_on_hydraulic_plant_matches_solve_ivp():
    pl = plants.hydraulic(25.0, 0.35, 1.2)
    Q, P, S = 400.0, 1.0, 50.0
    T = 0.01
    rng = np.random.default_rng(7)
    r = np.cumsum(rng.normal(scale=0.02, size=61))
    sol = lqtrack.solve(pl, refs.samples(r, T), Q=Q, P=P, S=S, horizon="finite")
    x0 = np.array([r[0], 0.0, 0.0])
    Rs, hs, xs = _ivp_solution(
        pl.A, pl.B, pl.D, np.array([[Q]]), np.array([[P]]), np.array([[S]]), r, T, x0
    )
    Gs = -(pl.B.T @ Rs) / P
    np.testing.assert_allclose(sol.G[:, 0], Gs, rtol=0, atol=1e-8 * np.abs(Gs).max())
    np.testing.assert_allclose(sol.h[:, 0], hs, rtol=0, atol=1e-8 * np.abs(hs).max())
    np.testing.assert_allclose(sol.x_opt[:, 0], xs, rtol=0, atol=1e-8 * np.abs(xs).max())


def test_pydrake_finite_horizon_agrees_when_installed():
    """Cross-check of the time-varying gain with Drake's FiniteHorizonLinearQuadraticRegulator
    (u = -K(t) x, so G = -K); Drake integrates the Riccati equation with its own error
    control, hence the looser tolerance. The solve_ivp test above always runs."""
    primitives = pytest.importorskip(
        "pydrake.systems.primitives", reason="pydrake is not installed (optional cross-check)"
    )
    controllers = pytest.importorskip("pydrake.systems.controllers")
    pl = plants.hydraulic(25.0, 0.35, 1.2)
    Q, P, S, T, N = 400.0, 1.0, 50.0, 0.01, 61
    sol = lqtrack.solve(pl, refs.samples(np.zeros(N), T), Q=Q, P=P, S=S, horizon="finite")
    system = primitives.LinearSystem(pl.A, pl.B, pl.D, np.zeros((1, 1)))
    context = system.CreateDefaultContext()
    system.get_input_port(0).FixValue(context, [0.0])
    options = controllers.FiniteHorizonLinearQuadraticRegulatorOptions()
    options.Qf = S * pl.D.T @ pl.D
    tf = (N - 1) * T
    result = controllers.FiniteHorizonLinearQuadraticRegulator(
        system, context, 0.0, tf, Q * pl.D.T @ pl.D, np.array([[P]]), options
    )
    K = np.array([result.K.value(k * T) for k in range(N)]).reshape(N, 1, 3)
    np.testing.assert_allclose(sol.G[:, 0], -K, rtol=0, atol=1e-5 * np.abs(K).max())


def test_continuous_and_discrete_agree_to_first_order_in_T():
    """The discrete (ZOH, sampled cost) solution converges to the continuous one as T -> 0,
    with error O(T): the fitted slope of log(error) against log(T) is 1."""
    pl = plants.double_integrator()
    errs_g, errs_u, Ts = [], [], [0.008, 0.004, 0.002, 0.001]
    for T in Ts:
        t = np.arange(round(4.0 / T) + 1) * T
        r = np.sin(1.5 * t)  # smooth, so only the discretisation differs
        ref = refs.samples(r, T)
        c = lqtrack.solve(pl, ref, Q=400.0, P=1.0, horizon="infinite")
        d = lqtrack.solve(pl, ref, Q=400.0, P=1.0, horizon="infinite", method="discrete")
        errs_g.append(np.abs(c.G - d.G).max())
        k = t < 3.0  # away from t_f
        errs_u.append(np.abs(c.u_opt[k] - d.u_opt[k]).max())
    for errs in (errs_g, errs_u):
        slope = np.polyfit(np.log(Ts), np.log(errs), 1)[0]
        assert 0.9 < slope < 1.1, (slope, errs)


def test_multi_axis_per_axis_plants_equal_single_axis_solves():
    T = 0.01
    t = np.arange(300) * T
    r = np.stack([np.sin(t), 0.3 * t, np.cos(2 * t)], -1)
    pls = [
        plants.hydraulic(40.0, 0.3, 1.0),
        plants.hydraulic(55.0, 0.5, 2.0),
        plants.hydraulic(70.0, 0.2, 0.5),
    ]
    Q = [100.0, 200.0, 50.0]
    for horizon in ("finite", "infinite"):
        sol = lqtrack.solve(pls, refs.samples(r, T), Q=Q, S=[1.0, 0.0, 3.0], horizon=horizon)
        for j in range(3):
            one = lqtrack.solve(
                pls[j], refs.samples(r[:, j], T), Q=Q[j], S=[1.0, 0.0, 3.0][j], horizon=horizon
            )
            # the batched solve takes the exact time-varying step on an axis whose gain has
            # already converged where the single solve takes the constant one: equal to the
            # solver's accuracy (1e-10 of the array's scale), not bit for bit
            for a, b in (
                (sol.G[:, j], one.G[:, 0]),
                (sol.h[:, j], one.h[:, 0]),
                (sol.x_opt[:, j], one.x_opt[:, 0]),
            ):
                np.testing.assert_allclose(a, b, rtol=0, atol=1e-10 * np.abs(b).max())


def test_u_opt_and_y_opt_follow_from_the_law():
    pl = plants.hydraulic(50.0, 0.4, 1.0)
    ref = refs.sawtooth(0.2, 0.5, 1, 0.01, t_start=0.5, t_end=3.0)
    sol = lqtrack.solve(pl, ref, Q=300.0, horizon="finite", S=2.0)
    u = np.einsum("kjmn,kjn->kjm", sol.G, sol.x_opt) + sol.u_ff
    np.testing.assert_allclose(sol.u_opt, u, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(sol.y_opt[:, :, 0], sol.x_opt[:, :, 0], rtol=0, atol=0)
    # the ZOH discrete prediction is the plant's exact response to its own control sequence
    d = lqtrack.solve(pl, ref, Q=300.0, horizon="finite", S=2.0, method="discrete")
    Ad, Bd, *_ = cont2discrete((pl.A, pl.B, pl.D, np.zeros((1, 1))), 0.01, method="zoh")
    x = d.x_opt[:, 0]
    x_next = x[:-1] @ Ad.T + d.u_opt[:-1, 0] @ Bd.T
    np.testing.assert_allclose(x[1:], x_next, rtol=0, atol=1e-10 * np.abs(x).max())


def test_accel_ff_on_smooth_reference_tracks_exactly():
    """§4 (21)-(25): with acceleration feedforward the error dynamics are autonomous, so from
    a start on the reference the predicted trajectory is the reference itself."""
    ref = refs.polyline(
        [[0.0, 0.0], [0.5, 0.0], [0.5, 0.4]], 0.5, 0.01, t_start=0.5, t_end=3.5, blend=0.3
    )
    sol = lqtrack.solve(plants.double_integrator(), ref, Q=1e4, horizon="infinite", accel_ff=True)
    np.testing.assert_allclose(sol.y_opt[:, :, 0], ref.r, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sol.u_opt[:, :, 0], ref.rddot, rtol=0, atol=1e-9)
    G = sol.G[0, 0, 0]
    uff = ref.rddot - G[0] * ref.r - G[1] * ref.rdot
    np.testing.assert_allclose(sol.u_ff[:, :, 0], uff, rtol=1e-14, atol=1e-12)


def test_accel_ff_refuses_reference_with_corners():
    ref = refs.polyline([[0.0], [1.0], [0.0]], 1.0, 0.01)
    with pytest.raises(InputError, match="rddot"):
        lqtrack.solve(plants.double_integrator(), ref, Q=1e4, accel_ff=True)
    with pytest.raises(InputError, match="double integrator"):
        lqtrack.solve(
            plants.single_integrator(),
            refs.samples(np.zeros(5), 0.01, rdot=np.zeros(5), rddot=np.zeros(5)),
            accel_ff=True,
        )


def test_bad_problems_are_refused():
    ref = refs.samples(np.zeros(20), 0.01)
    di = plants.double_integrator()
    with pytest.raises(InputError, match="positive definite"):
        lqtrack.solve(di, ref, P=0.0)
    with pytest.raises(InputError, match="semidefinite"):
        lqtrack.solve(di, ref, Q=-1.0)
    with pytest.raises(InputError, match="semidefinite"):
        lqtrack.solve(di, ref, S=-1.0)
    with pytest.raises(InputError, match="method"):
        lqtrack.solve(di, ref, method="euler")
    with pytest.raises(InputError, match="horizon"):
        lqtrack.solve(di, ref, horizon="long")
    with pytest.raises(InputError, match="feedback"):
        lqtrack.solve(di, ref, feedback=[[1.0, 2.0, 3.0]])
    with pytest.raises(SolverError, match="not stable"):
        lqtrack.solve(di, ref, feedback=[[1.0, 0.0]])
    # Q = 0: the double integrator's unstable modes are invisible in the cost
    with pytest.raises(SolverError, match="detectable"):
        lqtrack.solve(di, ref, Q=0.0, horizon="infinite")
    # an uncontrollable unstable mode
    bad = plants.lti([[1.0, 0.0], [0.0, -1.0]], [[0.0], [1.0]], [[1.0, 1.0]])
    with pytest.raises(SolverError, match="stabilizable"):
        lqtrack.solve(bad, ref, horizon="infinite")
    with pytest.raises(SolverError, match="stabilizable"):
        lqtrack.solve(bad, ref, horizon="infinite", method="discrete")
    # ... yet the finite horizon is well posed and gives finite tables
    sol = lqtrack.solve(bad, ref, horizon="finite")
    assert np.all(np.isfinite(sol.G)) and np.all(np.isfinite(sol.h))
    with pytest.raises(InputError, match="outputs"):
        lqtrack.solve(plants.lti(np.eye(2), np.eye(2), np.eye(2)), ref)
    with pytest.raises(InputError, match="sequence of 1"):
        lqtrack.solve([di, di], ref)


@pytest.mark.parametrize("method", ["continuous", "discrete"])
def test_terminal_hold_keeps_the_final_position(method):
    """terminal='hold': h(t_f) is the steady adjoint of the reference held at r(t_f), so a
    reference at rest at the end gives a prediction at rest there (y = r, u = 0), unlike (18)
    with S = 0, which lets go of the position near t_f."""
    T = 0.01
    ref = refs.polyline([[0.0], [0.4]], 0.5, T, t_start=0.2, t_end=3.0)
    pl = plants.hydraulic(50.0, 0.4, 1.0)
    hold = lqtrack.solve(pl, ref, Q=300.0, horizon="infinite", method=method, terminal="hold")
    np.testing.assert_allclose(hold.y_opt[-50:, 0, 0], 0.4, rtol=0, atol=1e-6)
    np.testing.assert_allclose(hold.u_opt[-50:, 0, 0], 0.0, rtol=0, atol=1e-5)
    paper = lqtrack.solve(pl, ref, Q=300.0, horizon="infinite", method=method)
    assert abs(paper.y_opt[-1, 0, 0] - 0.4) > 0.01
    with pytest.raises(InputError, match="terminal"):
        lqtrack.solve(pl, ref, terminal="hold", horizon="finite")


def test_stiff_sample_is_split_and_stays_exact():
    """K Kp T = 5: one sample spans five loop time constants; the solver splits it into
    sub-steps and still meets the closed form of (42)-(43)."""
    K, Kp, T = 2.0, 250.0, 0.01
    rng = np.random.default_rng(3)
    r = np.cumsum(rng.normal(scale=0.01, size=120))
    sol = lqtrack.solve(
        plants.single_integrator(K), refs.samples(r, T), Q=Kp**2, horizon="infinite"
    )
    h = _sum_closed_form_42(r, T, K, Kp)
    np.testing.assert_allclose(sol.h[:, 0, 0], h, rtol=0, atol=1e-10 * np.abs(h).max())


def _textbook_discrete(Ad, Bd, D, Q, P, S, r, T):
    """The Riccati difference equation and its affine part, one plain loop (docs/method.md)."""
    N = r.shape[0]
    R = D.T @ S @ D
    h = -(D.T @ S) @ r[-1]
    G = np.empty((N, Bd.shape[1], Ad.shape[0]))
    uff = np.empty((N, Bd.shape[1]))
    for k in range(N - 1, -1, -1):
        W = T * P + Bd.T @ R @ Bd
        G[k] = -np.linalg.solve(W, Bd.T @ R @ Ad)
        uff[k] = -np.linalg.solve(W, Bd.T @ h)
        Ac = Ad + Bd @ G[k]
        R = T * D.T @ Q @ D + Ac.T @ R @ Ac + G[k].T @ (T * P) @ G[k]
        h = Ac.T @ h - T * (D.T @ Q) @ r[k]
    return G, uff


def test_discrete_finite_horizon_matches_textbook_loop():
    pl = plants.hydraulic(40.0, 0.3, 1.5)
    T = 0.01
    t = np.arange(1500) * T
    r = 0.2 * np.sin(0.7 * t) + 0.05 * t
    sol = lqtrack.solve(pl, refs.samples(r, T), Q=900.0, P=1.0, S=10.0, method="discrete")
    Ad, Bd, *_ = cont2discrete((pl.A, pl.B, pl.D, np.zeros((1, 1))), T, method="zoh")
    G, uff = _textbook_discrete(
        Ad, Bd, pl.D, np.eye(1) * 900.0, np.eye(1), np.eye(1) * 10.0, r[:, None], T
    )
    np.testing.assert_allclose(sol.G[:, 0], G, rtol=0, atol=1e-10 * np.abs(G).max())
    np.testing.assert_allclose(sol.u_ff[:, 0], uff, rtol=0, atol=1e-10 * np.abs(uff).max())


def test_double_integrator_h_solves_35_to_38():
    """§4: h1' = -g1 h2 + q r, h2' = -h1 - g2 h2 (35)-(36), h(t_f) = (-s r(t_f), 0) (37)-(38)
    with the steady gains, integrated by scipy interval by interval (r linear on each)."""
    q, s, T = 400.0, 3.0, 0.01
    g1, g2 = -np.sqrt(q), -np.sqrt(2 * np.sqrt(q))
    t = np.arange(150) * T
    r = np.where(t < 0.5, 0.0, t - 0.5)
    sol = lqtrack.solve(
        plants.double_integrator(), refs.samples(r, T), Q=q, S=s, horizon="infinite"
    )
    y = np.array([-s * r[-1], 0.0])
    hs = [y]
    for k in range(len(t) - 2, -1, -1):
        beta = (r[k + 1] - r[k]) / T

        def rhs(tt, h, k=k, beta=beta):
            rt = r[k] + beta * (tt - t[k])
            return [-g1 * h[1] + q * rt, -h[0] - g2 * h[1]]

        y = solve_ivp(
            rhs,
            (t[k + 1], t[k]),
            y,
            method="DOP853",
            rtol=1e-12,
            atol=1e-12 * (np.abs(y).max() + 1),
        ).y[:, -1]
        hs.append(y)
    hs = np.array(hs[::-1])
    np.testing.assert_allclose(sol.h[:, 0], hs, rtol=0, atol=1e-9 * np.abs(hs).max())
    np.testing.assert_allclose(sol.u_ff[:, 0, 0], -hs[:, 1], rtol=0, atol=1e-9 * np.abs(hs).max())


@pytest.mark.parametrize("method", ["continuous", "discrete"])
def test_a_trajectory_that_overflows_is_refused_naming_it(method):
    """x stays finite from x0 = 1e307 (the closed loop is stable) but u = G x + u_ff with the
    steady gain's -sqrt(q) = -100 on the position does not fit a double: the solver refuses,
    naming u_opt (the recursions test what they write; no pass of its own)."""
    ref = refs.samples(np.zeros(5000), 0.001)
    with pytest.raises(SolverError, match="non-finite u_opt"):
        lqtrack.solve(plants.double_integrator(), ref, Q=1e4, x0=[1e307, 0.0], method=method)
    lqtrack.solve(plants.double_integrator(), ref, Q=1e4, x0=[1e307, 0.0], method=method,
                  predict=False)

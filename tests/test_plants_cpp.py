"""The emulated hardware (C++, through the bindings) against scipy and independent formulas.

Every reference below is written out here from the paper's equations or physics, or computed by
scipy: the ZOH matrices (cont2discrete), the linear responses (lsim and the closed-form ramp
response), the arm dynamics (a Lagrangian written link by link, integrated by solve_ivp), and a
Python transcription of the published xoshiro256** / splitmix64 algorithms.
"""

import math

import numpy as np
import pytest
from scipy import stats
from scipy.integrate import solve_ivp
from scipy.linalg import expm
from scipy.signal import cont2discrete, lsim

from lqtrack import _runtime


def hydraulic_abd(omega_h: float, zeta: float, K: float):
    """The hydraulic joint (7)-(9), z = (q, q', q'')."""
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, -(omega_h**2), -2 * zeta * omega_h]])
    B = np.array([[0.0], [0.0], [K * omega_h**2]])
    D = np.array([[1.0, 0.0, 0.0]])
    return A, B, D


JOINTS = [(62.8, 0.3, 1.0), (120.0, 0.6, 2.5), (18.5, 0.2, 0.7)]


def test_factories_match_the_paper():
    for omega_h, zeta, K in JOINTS:
        for got, want in zip(_runtime.hydraulic_axis(omega_h, zeta, K),
                             hydraulic_abd(omega_h, zeta, K), strict=True):
            np.testing.assert_array_equal(got, want)
    A, B, D = _runtime.single_integrator_axis(2.0)
    np.testing.assert_array_equal(A, [[0.0]])
    np.testing.assert_array_equal(B, [[2.0]])
    A, B, D = _runtime.double_integrator_axis()
    np.testing.assert_array_equal(A, [[0.0, 1.0], [0.0, 0.0]])
    np.testing.assert_array_equal(B, [[0.0], [1.0]])
    np.testing.assert_array_equal(D, [[1.0, 0.0]])


@pytest.mark.parametrize("T", [0.01, 0.001])
def test_hydraulic_zoh_matches_cont2discrete(T):
    plant = _runtime.HydraulicPlant(axes=3, omega_h=[j[0] for j in JOINTS],
                                    zeta=[j[1] for j in JOINTS], K=[j[2] for j in JOINTS], T=T)
    Ad, Bd = plant.transitions
    for j, (omega_h, zeta, K) in enumerate(JOINTS):
        A, B, D = hydraulic_abd(omega_h, zeta, K)
        Ad_ref, Bd_ref, *_ = cont2discrete((A, B, D, np.zeros((1, 1))), T, method="zoh")
        np.testing.assert_allclose(Ad[j], Ad_ref, rtol=0, atol=1e-12 * np.abs(Ad_ref).max())
        np.testing.assert_allclose(Bd[j], Bd_ref, rtol=0, atol=1e-12 * np.abs(Bd_ref).max())


def ramp_response(omega: float, zeta: float, t: np.ndarray) -> np.ndarray:
    """z1 / (K v) from rest: unit-ramp response of omega^2 / (s^2 + 2 zeta omega s + omega^2)."""
    wd = omega * math.sqrt(1 - zeta**2)
    return t - 2 * zeta / omega + np.exp(-zeta * omega * t) * (
        (2 * zeta / omega) * np.cos(wd * t) + ((2 * zeta**2 - 1) / wd) * np.sin(wd * t))


def test_hydraulic_response_matches_lsim_and_closed_form():
    T, N = 0.01, 400
    omega_h, zeta, K = JOINTS[0]
    plant = _runtime.HydraulicPlant(omega_h=omega_h, zeta=zeta, K=K, T=T, sense="state")
    rng = np.random.default_rng(7)
    v = np.repeat(rng.uniform(-1, 1, N // 40), 40)  # piecewise-constant valve signal
    run = plant.simulate(v[:, None])
    t = np.arange(N) * T
    np.testing.assert_array_equal(run["t"], t)
    A, B, _ = hydraulic_abd(omega_h, zeta, K)
    _, _, x_ref = lsim((A, B, np.eye(3), np.zeros((3, 1))), v, t, interp=False)
    scale = np.abs(x_ref).max(axis=0)
    np.testing.assert_allclose(run["y"], x_ref, rtol=0, atol=1e-10 * scale.max())

    step = _runtime.HydraulicPlant(omega_h=omega_h, zeta=zeta, K=K, T=T).simulate(
        np.full((N, 1), 0.4))
    np.testing.assert_allclose(step["ytrue"][:, 0], K * 0.4 * ramp_response(omega_h, zeta, t),
                               rtol=0, atol=1e-12)


@pytest.mark.parametrize("a", [0.0, 0.08, -0.15])
def test_valve_saturation_and_asymmetry_give_the_steady_velocity(a):
    K, v_max = 1.6, 0.5
    plant = _runtime.HydraulicPlant(axes=3, omega_h=50.0, zeta=0.5, K=K, v_max=v_max,
                                    asymmetry=a, sense="state")
    u = np.tile([3.0, -0.25, 0.3], (400, 1))  # 4 s: transients decay like e^{-100}
    z = plant.simulate(u)["y"][-1].reshape(3, 3)
    np.testing.assert_allclose(z[:, 1], [K * (1 + a) * v_max, K * (1 - a) * -0.25,
                                         K * (1 + a) * 0.3], rtol=0, atol=1e-12)
    assert plant.valve(0, -9.0) == -v_max * (1 - a)


def test_linear_plant_per_axis_and_time():
    A = np.array([[[0.0, 1.0], [-4.0, -0.4]], [[0.0, 1.0], [-25.0, -1.0]]])
    B = np.array([[[0.0], [4.0]], [[0.0], [25.0]]])
    D = np.array([[1.0, 0.0]])
    x0 = np.array([[0.1, 0.0], [-0.2, 0.3]])
    T = 0.02
    plant = _runtime.LinearPlant({"A": A, "B": B}, D=D, axes=2, x0=x0, T=T, t0=1.5)
    Ad, _ = plant.transitions
    for j in range(2):
        np.testing.assert_allclose(Ad[j], expm(A[j] * T), rtol=0, atol=1e-13)
    run = plant.simulate(np.zeros((50, 2)))
    np.testing.assert_array_equal(run["t"], 1.5 + np.arange(50) * T)
    # free response from x0: x_k = e^{A k T} x0 = V e^{Lambda k T} V^-1 x0 (distinct eigenvalues)
    t = np.arange(50) * T
    for j in range(2):
        lam, V = np.linalg.eig(A[j])
        want = ((V * np.exp(np.outer(t, lam))[:, None, :]) @ np.linalg.solve(V, x0[j]))[:, 0]
        np.testing.assert_allclose(run["y"][:, j], want.real, rtol=0, atol=1e-13)
    assert plant.time == 1.5 + 50 * T


ARM = {"l1": 0.8, "l2": 0.6, "m1": 3.0, "m2": 2.0, "lc1": 0.35, "lc2": 0.25, "I1": 0.16,
       "I2": 0.06, "g": 9.81}


def lagrangian_rhs(p: dict, tau: np.ndarray):
    """q'' of M(q) q'' = n(q, q') + tau (1), written from the link Jacobians (independent)."""
    l1, l2, m1, m2, lc1, lc2 = (p[k] for k in ("l1", "l2", "m1", "m2", "lc1", "lc2"))
    mp, g = p.get("payload", 0.0), p["g"]
    bv, bc, eps = p.get("viscous", (0, 0)), p.get("coulomb", (0, 0)), p.get("coulomb_velocity",
                                                                           0.01)

    def inertia(q):
        s1, c1, s12, c12 = np.sin(q[0]), np.cos(q[0]), np.sin(q[0] + q[1]), np.cos(q[0] + q[1])
        Jc1 = np.array([[-lc1 * s1, 0], [lc1 * c1, 0]])
        Jc2 = np.array([[-l1 * s1 - lc2 * s12, -lc2 * s12], [l1 * c1 + lc2 * c12, lc2 * c12]])
        Jt = np.array([[-l1 * s1 - l2 * s12, -l2 * s12], [l1 * c1 + l2 * c12, l2 * c12]])
        return (m1 * Jc1.T @ Jc1 + p["I1"] * np.array([[1, 0], [0, 0]]) + m2 * Jc2.T @ Jc2
                + p["I2"] * np.ones((2, 2)) + mp * Jt.T @ Jt)

    def rhs(_t, s):
        q, qd = s[:2], s[2:]
        h = 1e-6  # M depends on q2 only (turning the whole arm changes no inertia)
        dq2 = np.array([0.0, h])
        dM = [np.zeros((2, 2)), (inertia(q + dq2) - inertia(q - dq2)) / (2 * h)]
        # Coriolis from the Christoffel symbols of M
        c = np.array([sum(0.5 * (dM[k][i, j] + dM[j][i, k] - dM[i][j, k]) * qd[j] * qd[k]
                          for j in range(2) for k in range(2)) for i in range(2)])
        c1, c12 = np.cos(q[0]), np.cos(q[0] + q[1])
        grav = g * np.array([(m1 * lc1 + (m2 + mp) * l1) * c1 + (m2 * lc2 + mp * l2) * c12,
                             (m2 * lc2 + mp * l2) * c12])
        fric = np.array([bv[i] * qd[i] + bc[i] * np.tanh(qd[i] / eps) for i in range(2)])
        qdd = np.linalg.solve(inertia(q), tau - c - grav - fric)
        return np.concatenate([qd, qdd])

    return rhs


def arm_against_scipy(params: dict, duration: float, **plant_kw) -> float:
    """Largest |q, q' difference| between the C++ arm and solve_ivp of the Lagrangian."""
    tau = np.array([4.0, -1.5])
    plant = _runtime.ArmPlant(params, q0=[0.2, 0.9], qd0=[1.0, -0.5], **plant_kw)
    N = round(duration / 0.01) + 1
    run = plant.simulate(np.tile(tau, (N, 1)))
    ref = solve_ivp(lagrangian_rhs(params, tau), (0.0, run["t"][-1]), [0.2, 0.9, 1.0, -0.5],
                    method="DOP853", rtol=1e-11, atol=1e-12, t_eval=run["t"])
    q = ref.y[:2, -1]
    l1, l2 = params["l1"], params["l2"]
    tip = [l1 * np.cos(q[0]) + l2 * np.cos(q.sum()), l1 * np.sin(q[0]) + l2 * np.sin(q.sum())]
    np.testing.assert_allclose(run["ytrue"][-1], tip, rtol=0, atol=1e-7)
    return float(np.abs(run["y"] - ref.y.T).max())


def test_arm_matches_an_independent_lagrangian_integrated_by_scipy():
    """Gravity, payload, viscous friction and torque at the default 1 kHz RK4."""
    params = {**ARM, "payload": 0.7, "viscous": [0.3, 0.1]}
    assert _runtime.ArmPlant(params).substeps == 10
    assert arm_against_scipy(params, 1.0) < 1e-7


def test_arm_coulomb_friction_matches_scipy_at_a_fine_sub_rate():
    """Regularised Coulomb friction, coulomb * tanh(q' / 0.01), through a velocity reversal
    (q2' crosses zero near t = 0.04 s). Its slope makes the ODE stiff near q' = 0, so this
    checks the equations at 10 kHz; docs/hardware.md gives the accuracy at 1 kHz."""
    params = {**ARM, "payload": 0.7, "viscous": [0.3, 0.1], "coulomb": [0.2, 0.4]}
    assert arm_against_scipy(params, 0.3, sub_rate=10000.0) < 1e-7


def test_arm_model_functions_and_limits():
    q = np.array([0.4, -1.2])
    M = _runtime.arm_inertia(q, **ARM)
    assert M[0, 1] == M[1, 0] and np.all(np.linalg.eigvalsh(M) > 0)
    h = 1e-6
    J = _runtime.arm_jacobian(q, **ARM)
    fd = np.column_stack([(_runtime.arm_tip(q + h * e, **ARM) - _runtime.arm_tip(q - h * e, **ARM))
                          / (2 * h) for e in np.eye(2)])
    np.testing.assert_allclose(J, fd, rtol=0, atol=1e-8)
    limited = _runtime.ArmPlant(ARM, tau_max=[1.0, 0.5]).simulate(np.tile([9.0, -9.0], (20, 1)))
    direct = _runtime.ArmPlant(ARM).simulate(np.tile([1.0, -0.5], (20, 1)))
    np.testing.assert_array_equal(limited["y"], direct["y"])


@pytest.mark.parametrize("kw,message", [
    ({"zeta": -0.1}, "plant.hydraulic.zeta = -0.1, expected"),
    ({"omega_h": 0.0}, "plant.hydraulic.omega_h = 0, expected"),
    ({"v_max": -1.0}, "plant.hydraulic.v_max = -1, expected"),
    ({"T": 0.0}, "plant.hydraulic.T = 0, expected"),
])
def test_hydraulic_config_errors_name_the_key(kw, message):
    with pytest.raises(ValueError, match=message.replace(".", r"\.")):
        _runtime.HydraulicPlant(**kw)


def test_unknown_and_malformed_parameters_refused():
    with pytest.raises(ValueError, match="unknown parameter 'omega'"):
        _runtime.HydraulicPlant(omega=3.0)
    with pytest.raises(ValueError, match="zeta must be a number or 2 values"):
        _runtime.HydraulicPlant(axes=2, zeta=[0.3, 0.4, 0.5])
    with pytest.raises(ValueError, match=r"plant\.arm\.sub_rate = 500"):
        _runtime.ArmPlant(sub_rate=500.0)
    with pytest.raises(ValueError, match=r"card\.fault\[0\]\.channel = 4"):
        _runtime.EmulatedIo(_runtime.HydraulicPlant(), fault=[{"kind": "nan", "channel": 4}])
    with pytest.raises(ValueError, match="kind = 'boom'"):
        _runtime.EmulatedIo(_runtime.HydraulicPlant(), fault=[{"kind": "boom"}])


def constant_card(values, **io):
    """A card over single integrators (K = 1) holding `values` while the D/A writes 0."""
    values = np.asarray(values, float)
    plant = _runtime.LinearPlant(A=[[0.0]], B=[[1.0]], D=[[1.0]], axes=len(values),
                                 x0=values[:, None])
    return _runtime.EmulatedIo(plant, **io)


def test_quantisation_and_dac_are_exact():
    x = np.array([0.0123456, -2.7183, 7.5, 0.49999])
    card = constant_card(x, adc_quantum=[1e-3, 2 * np.pi / 4096, 0.0, 1.0], adc_min=-5.0,
                         adc_max=5.0, dac_min=-10.0, dac_max=10.0, dac_bits=12)
    u = np.array([[3.3, 11.0, -11.0, 0.0]])
    run = card.run(u)
    np.testing.assert_array_equal(run["y"][0], [0.012, -1772 * (2 * np.pi / 4096), 5.0, 0.0])
    lsb = 20.0 / 4096
    np.testing.assert_array_equal(run["dac"][0], [-10 + 2724 * lsb, 10 - lsb, -10.0, 0.0])


def test_noise_is_reproducible_with_the_right_mean_and_std():
    N = 20000
    runs = [constant_card([1.0, 2.0], noise_std=[0.3, 0.0], seed=s).run(np.zeros((N, 2)))["y"]
            for s in (99, 99, 100)]
    assert runs[0].tobytes() == runs[1].tobytes()
    assert not np.array_equal(runs[0][:, 0], runs[2][:, 0])
    np.testing.assert_array_equal(runs[0][:, 1], 2.0)
    e = runs[0][:, 0] - 1.0
    assert abs(e.mean()) < 5 * 0.3 / math.sqrt(N)
    assert abs(e.std() - 0.3) < 5 * 0.3 / math.sqrt(2 * N)


MASK = (1 << 64) - 1


def splitmix64(state: int):
    state = (state + 0x9E3779B97F4A7C15) & MASK
    z = state
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
    return state, z ^ (z >> 31)


def xoshiro256ss(seed: int, count: int) -> list[int]:
    """xoshiro256** (Blackman and Vigna), state from splitmix64 of the seed."""
    s, x = [], seed
    for _ in range(4):
        x, z = splitmix64(x)
        s.append(z)

    def rotl(v, k):
        return ((v << k) | (v >> (64 - k))) & MASK

    out = []
    for _ in range(count):
        out.append((rotl((s[1] * 5) & MASK, 7) * 9) & MASK)
        t = (s[1] << 17) & MASK
        s[2] ^= s[0]
        s[3] ^= s[1]
        s[1] ^= s[2]
        s[0] ^= s[3]
        s[2] ^= t
        s[3] = rotl(s[3], 45)
    return out


def test_rng_is_xoshiro256starstar():
    assert splitmix64(0)[1] == 0xE220A8397B1DCDAF  # published first output for seed 0
    want = xoshiro256ss(2024, 8)
    rng = _runtime.Rng(2024)
    assert [rng.next_u64() for _ in range(8)] == want
    u = [(w >> 11) * 2.0**-53 for w in xoshiro256ss(5, 4)]
    rng = _runtime.Rng(5)
    assert [rng.uniform() for _ in range(4)] == u


def test_rng_normals_are_standard_normal():
    # Against scipy's N(0, 1): the Kolmogorov-Smirnov test on 2^18 draws (fixed seed, so the
    # outcome is fixed; p > 1e-3 is what an exact generator passes 999 seeds in 1000), and the
    # variance within 5 standard errors sqrt(2/n). The batch equals n single draws.
    n = 1 << 18
    x = _runtime.Rng(7).normals(n)
    assert stats.kstest(x, "norm").pvalue > 1e-3
    assert abs(x.var() - 1.0) < 5 * np.sqrt(2 / n)
    rng = _runtime.Rng(7)
    assert [rng.normal() for _ in range(100)] == list(x[:100])
    with pytest.raises(ValueError, match="n must be"):
        _runtime.Rng(1).normals(-1)


def test_each_fault_kind_on_its_ticks_and_channels():
    faults = [
        {"tick": 2, "ticks": 2, "channel": 0, "kind": "nan"},
        {"tick": 5, "ticks": 1, "channel": 1, "kind": "inf"},
        {"tick": 6, "ticks": 1, "channel": 2, "kind": "-inf"},
        {"tick": 7, "ticks": 3, "channel": "all", "kind": "value", "value": 1e6},
        {"tick": 11, "ticks": 1, "channel": 2, "kind": "offset", "value": 0.25},
        {"tick": 13, "ticks": 2, "channel": 1, "kind": "stale"},
    ]
    # channel 1 ramps (u = 1 on a K = 1 integrator) so stale values are visible
    plant = _runtime.LinearPlant(A=[[0.0]], B=[[1.0]], D=[[1.0]], axes=3,
                                 x0=[[1.0], [0.0], [3.0]], T=0.01)
    card = _runtime.EmulatedIo(plant, fault=faults)
    N = 18
    run = card.run(np.tile([0.0, 1.0, 0.0], (N, 1)))
    want = np.column_stack([np.ones(N), 0.01 * np.arange(N), np.full(N, 3.0)])
    want[2:4, 0] = np.nan
    want[5, 1] = np.inf
    want[6, 2] = -np.inf
    want[7:10, :] = 1e6
    want[11, 2] += 0.25
    want[13:15, 1] = want[12, 1]  # stale: the old value is held
    np.testing.assert_allclose(run["y"], want, rtol=0, atol=1e-15)  # NaN and +-Inf compare equal
    np.testing.assert_array_equal(run["fresh"], [k not in (13, 14) for k in range(N)])
    np.testing.assert_allclose(run["ytrue"][:, 1], 0.01 * np.arange(N), rtol=0, atol=1e-15)

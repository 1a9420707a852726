"""The runtime's own C++ unit tests (cpp/tests), run under ASan+UBSan with -Werror."""

import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, SANITIZER_ENV
from lqtrack.tables import Tables, replace, write_tables

CPP_TESTS = sorted(p.stem for p in (ROOT / "cpp" / "tests").glob("*.cpp"))


def _layout_tables() -> Tables:
    """cpp/tests/test_table.cpp's layout fixture: values encode (array, k, j, i)."""
    k, j, i = np.arange(4)[:, None, None], np.arange(2)[None, :, None], np.arange(3)
    return Tables(law="fixed_feedback", T=0.01, t0=0.0,
                  G=(100.0 * k + 10 * j)[..., None].astype(float), F=np.array([[[7.0]], [[8.0]]]),
                  Kv=np.array([[[9.0]], [[10.0]]]), r=1000.0 + 100 * k + 10 * j,
                  u_ff=2000.0 + 100 * k + 10 * j, h=3000.0 + 100 * k + 10 * j + i,
                  provenance={"tool": "cpp test"})


def _p_table(J: int, N: int, Kp: float, Kv: float, r: np.ndarray, T: float = 0.01) -> Tables:
    """A P-law table (44)/(46) for J axes: G = -Kp, F = Kp, Kv, reference r (N, J), u_ff = 0."""
    return Tables(law="p_feedback", T=T, t0=0.0, G=np.full((1, J, 1, 1), -Kp),
                  F=np.full((J, 1, 1), Kp), Kv=np.full((J, 1, 1), Kv),
                  r=np.asarray(r, dtype=float).reshape(N, J, 1), u_ff=np.zeros((N, J, 1)),
                  h=np.zeros((N, J, 1)), provenance={"tool": "cpp test"})


def _ramp(N: int, J: int, slope: float, T: float) -> np.ndarray:
    """r[k, j] = slope (j + 1) k T, in the C++ tests' order of operations."""
    return (slope * (np.arange(J) + 1.0))[None, :] * np.arange(N, dtype=float)[:, None] * T


def _libm(f, x: np.ndarray) -> np.ndarray:
    """f (math.sin, math.cos: the C library's, as the C++ tests call it) elementwise."""
    return np.array([f(v) for v in x.ravel()]).reshape(x.shape)


def _wave(N: int, J: int, T: float) -> np.ndarray:
    """r[k, j] = 0.3 sin(0.7 (j + 1) k T) (test_no_alloc.cpp)."""
    return 0.3 * _libm(math.sin, (0.7 * (np.arange(J) + 1.0))[None, :]
                       * np.arange(N, dtype=float)[:, None] * T)


def _controller_tables() -> dict[str, Tables]:
    """cpp/tests/test_controller.cpp's tables; the values it expects are worked out there."""
    T = 0.01
    arm = [0.9, 0.7, 2.0, 1.5, 0.4, 0.3, 0.1, 0.05, 9.81]  # l1 l2 m1 m2 lc1 lc2 I1 I2 g
    watchdog = _p_table(1, 50, 5.0, 0.0, _ramp(50, 1, 1.0, T))
    return {
        "controller_p_velocity.lqt": _p_table(1, 5, 2.0, 0.5, [0.0, 0.01, 0.03, 0.06, 0.10]),
        "controller_repeat.lqt": _p_table(1, 4, 4.0, 0.25, [1.0, 2.0, 3.0, 4.0]),
        "controller_state_feedback.lqt": Tables(
            law="lq_discrete", T=T, t0=0.0, G=-np.arange(1.0, 13.0).reshape(3, 2, 1, 2),
            F=np.zeros((2, 1, 1)), Kv=np.zeros((2, 1, 1)),
            r=np.array([0, 0, 0.1, 0.2, 0.2, 0.4]).reshape(3, 2, 1),
            u_ff=np.array([0.5, 0.6, 0.7, 0.8, 0.9, 1.0]).reshape(3, 2, 1),
            h=np.zeros((3, 2, 2)), provenance={"tool": "cpp test"}),
        "controller_faults.lqt": _p_table(1, 100, 5.0, 0.0, _ramp(100, 1, 0.5, T)),
        "controller_safe_states.lqt": _p_table(1, 60, 5.0, 0.0, _ramp(60, 1, 0.5, T)),
        "controller_watchdog.lqt": replace(
            watchdog, x_opt=np.zeros((50, 1, 1)),
            y_opt=(0.5 * np.arange(50.0) * T).reshape(50, 1, 1), u_opt=np.zeros((50, 1, 1))),
        "controller_huge_gain.lqt": _p_table(1, 10, 1e308, 0.0, np.zeros(10)),
        "controller_computed_torque.lqt": Tables(
            law="computed_torque", T=T, t0=0.0,
            G=np.array([-100.0, -14.1, -100.0, -14.1]).reshape(1, 2, 1, 2),
            F=np.zeros((2, 1, 1)), Kv=np.zeros((2, 1, 1)),
            r=np.array([1.0, 0.5, 1.01, 0.5, 1.02, 0.51]).reshape(3, 2, 1),
            u_ff=np.array([0.3, -0.2, 0.1, 0.0, 0.0, 0.0]).reshape(3, 2, 1),
            h=np.zeros((3, 2, 2)), model=np.array(arm), provenance={"tool": "cpp test"}),
        "controller_hil_ramp.lqt": _p_table(1, 400, 10.0, 0.0, _ramp(400, 1, 0.5, T)),
    }


def _no_alloc_tables() -> dict[str, Tables]:
    """cpp/tests/test_no_alloc.cpp's tables: N = 3000 samples at T = 0.01 for every law."""
    T, N = 0.01, 3000
    t = np.arange(N, dtype=float) * T
    wave3 = _wave(N, 3, T).reshape(N, 3, 1)
    return {
        "no_alloc_p_6_joints.lqt": _p_table(6, N, 8.0, 1.0, _wave(N, 6, T)),
        "no_alloc_lq_discrete.lqt": Tables(
            law="lq_discrete", T=T, t0=0.0,
            G=np.broadcast_to([-8.0, -0.05, -1e-4], (N, 3, 1, 3)).copy(),
            F=np.full((3, 1, 1), 8.0), Kv=np.zeros((3, 1, 1)), r=wave3,
            u_ff=np.full((N, 3, 1), 0.01), h=np.zeros((N, 3, 3)), x_opt=np.zeros((N, 3, 3)),
            y_opt=wave3, u_opt=np.zeros((N, 3, 1)), provenance={"tool": "cpp test"}),
        "no_alloc_computed_torque.lqt": Tables(
            law="computed_torque", T=T, t0=0.0,
            G=np.array([-100.0, -14.1, -100.0, -14.1]).reshape(1, 2, 1, 2),
            F=np.full((2, 1, 1), 100.0), Kv=np.full((2, 1, 1), 14.1),
            r=np.stack([1.2 + 0.2 * _libm(math.cos, t), 0.6 + 0.2 * _libm(math.sin, t)],
                       axis=1).reshape(N, 2, 1),
            u_ff=np.zeros((N, 2, 1)), h=np.zeros((N, 2, 2)),
            model=np.array([1.0, 1.0, 1.0, 1.0, 0.5, 0.5, 0.0833, 0.0833, 9.81]),
            provenance={"tool": "cpp test"}),
        "no_alloc_p_2_joints.lqt": _p_table(2, N, 8.0, 0.0, _wave(N, 2, T)),
        **_no_alloc_estimator_tables(),
        **_no_alloc_urdf_tables(),
        # preview (law 6): P loop Kp = 8 on 3 joints, kernel W_i = 0.01 * 0.9^i, 60 rows
        "no_alloc_preview.lqt": Tables(
            law="preview", T=T, t0=0.0, G=np.full((1, 3, 1, 1), -8.0),
            F=np.full((3, 1, 1), 8.0), Kv=np.zeros((3, 1, 1)), r=wave3, u_ff=None, h=None,
            kernel=np.broadcast_to((0.01 * 0.9 ** np.arange(60.0))[:, None, None, None],
                                   (60, 3, 1, 1)).copy(),
            preview=(1e-3, 40, 0.9**60), states=3, provenance={"tool": "cpp test"}),
        # constrained (law 7): per-sample G about x* = (the wave, 0, 0), u* = 0.01 clipped
        # to the wave's sign, on 3 joints measuring the state; no h
        "no_alloc_constrained.lqt": Tables(
            law="constrained", T=T, t0=0.0,
            G=np.broadcast_to([-8.0, -0.05, -1e-4], (N, 3, 1, 3)).copy(),
            F=np.zeros((3, 1, 1)), Kv=np.zeros((3, 1, 1)), r=wave3,
            u_ff=np.full((N, 3, 1), 0.01), h=None,
            x_opt=np.concatenate([wave3, np.zeros((N, 3, 2))], axis=2), y_opt=wave3,
            u_opt=0.01 * np.sign(wave3), states=3, provenance={"tool": "cpp test"}),
    }


def _urdf_chain() -> np.ndarray:
    """test_no_alloc.cpp's 7-joint chain in the exported layout (docs/arms.md): axes z, y, x in
    turn (joint 3 prismatic), joint i at (0, 0.05 i, 0.3) from its parent, mass 1 + i, centre
    of mass 0.15 m up, inertia 0.01 I, damping 0.1, friction 0.2, effort 50; the frame 0.1 m
    above joint 6."""
    head = [1, 7, 0, 0, -9.81, 6, *np.eye(3).ravel(), 0, 0, 0.1, 0, 0]
    joints = []
    for i in range(7):
        axis = np.eye(3)[(2, 1, 0)[i % 3]]
        joints += [i - 1, 2 if i == 3 else 1, *axis, *np.eye(3).ravel(), 0, 0.05 * i, 0.3,
                   1.0 + i, 0, 0, 0.15, 0.01, 0, 0, 0.01, 0, 0.01, 0.1, 0.2, 0, 0, 0, 50]
    return np.array(head + joints, dtype=float)


def _no_alloc_urdf_tables() -> dict[str, Tables]:
    """Law 10 on the chain: 3 task axes (x, y, z) on a circle of 0.05 m about the frame's start
    (0, 1.05, 2.2), null-space gains 4 and 4; 7 joint axes on the wave. G = [-100, -14.1],
    F = 100."""
    N, T = 3000, 0.01
    t = np.arange(N) * T
    circle = np.stack([0.05 * _libm(math.sin, t), 1.05 + 0.05 * _libm(math.cos, t) - 0.05,
                       np.full(N, 2.2)], axis=1)
    out = {}
    for name, r, params in (
            ("no_alloc_urdf_task.lqt", circle, [1, 0, 1, 2, 4.0, 4.0, 0.01] + [0.0] * 7),
            ("no_alloc_urdf_joint.lqt", _wave(N, 7, T),
             [0, -1, -1, -1, 0.0, 0.0, 0.01] + [0.0] * 7)):
        J = r.shape[1]
        out[name] = Tables(law="urdf_torque", T=T, t0=0.0,
                           G=np.broadcast_to([-100.0, -14.1], (1, J, 1, 2)).copy(),
                           F=np.full((J, 1, 1), 100.0), Kv=np.zeros((J, 1, 1)),
                           r=r.reshape(N, J, 1), u_ff=np.zeros((N, J, 1)), h=np.zeros((N, J, 2)),
                           model=np.array(params, dtype=float), urdf_model=_urdf_chain(),
                           provenance={"tool": "cpp test"})
    return out


def _no_alloc_estimator_tables() -> dict[str, Tables]:
    """The estimator's laws for test_no_alloc.cpp: the filter of the runtime's default joint
    (omega_h = 62.8, zeta = 0.3, K = 1) at 1 kHz, sigma_w = 0.01, sigma_v = 1e-4; law 8 at
    T = 0.001 on 3 joints (G = [-8 -0.05 -1e-4], the wave as r and y_opt), law 9 at T = 0.01
    on 2 joints (Kp = 8)."""
    from lqtrack.model.plants import hydraulic
    from lqtrack.solution.estimator import estimator_sections, kalman_design

    pl = hydraulic(62.8, 0.3, 1.0)
    design = kalman_design(pl.A, pl.B, pl.D, 1e-3, 0.01, 1e-4)
    N, T = 3000, 1e-3
    wave3 = _wave(N, 3, T).reshape(N, 3, 1)
    lq = Tables(law="lq_estimated", T=T, t0=0.0,
                G=np.broadcast_to([-8.0, -0.05, -1e-4], (1, 3, 1, 3)).copy(),
                F=np.full((3, 1, 1), 8.0), Kv=np.zeros((3, 1, 1)), r=wave3,
                u_ff=np.zeros((N, 3, 1)), h=np.zeros((N, 3, 3)), x_opt=np.zeros((N, 3, 3)),
                y_opt=wave3, u_opt=np.zeros((N, 3, 1)), provenance={"tool": "cpp test"},
                **estimator_sections(design, 3))
    p = replace(_p_table(2, N, 8.0, 0.0, _wave(N, 2, 0.01)), law="p_estimated",
                h=np.zeros((N, 2, 3)), **estimator_sections(design, 2))  # n: the filter's
    return {"no_alloc_lq_estimated.lqt": lq, "no_alloc_p_estimated.lqt": p}


def _no_alloc_compact() -> Tables:
    """Written compact (test_no_alloc.cpp): lq_discrete on 3 joints whose gains are constant
    to sample 2500 and vary from there (the gain segment), with the watchdog's y_opt."""
    T, N = 0.01, 3000
    wave3 = _wave(N, 3, T).reshape(N, 3, 1)
    G = np.broadcast_to([-8.0, -0.05, -1e-4], (N, 3, 1, 3)).copy()
    G[2500:, :, 0, 0] = -8.0 + np.linspace(0.0, 4.0, 500)[:, None]
    return Tables(law="lq_discrete", T=T, t0=0.0, G=G, F=np.full((3, 1, 1), 8.0),
                  Kv=np.zeros((3, 1, 1)), r=wave3, u_ff=np.full((N, 3, 1), 0.01),
                  h=np.zeros((N, 3, 3)), x_opt=np.zeros((N, 3, 3)), y_opt=wave3,
                  u_opt=np.zeros((N, 3, 1)), provenance={"tool": "cpp test"})


@pytest.fixture(scope="module")
def table_fixtures(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The C++ tests' tables, written by the Python writer (the one writer of the format)."""
    d = tmp_path_factory.mktemp("cpp_tables")
    write_tables(d / "layout.lqt", _layout_tables())
    write_tables(d / "layout32.lqt", _layout_tables(), dtype="float32")
    r = np.repeat(np.arange(5.0), 2).reshape(5, 2, 1)
    write_tables(d / "p.lqt", Tables(
        law="p_feedback", T=0.01, t0=0.0, G=np.full((1, 2, 1, 1), -20.0),
        F=np.full((2, 1, 1), 20.0), Kv=np.zeros((2, 1, 1)), r=r, u_ff=np.zeros((5, 2, 1)),
        h=np.zeros((5, 2, 1)), provenance={"tool": "cpp test"},
        plant_model="double_integrator J=2 T=0.01"))
    for name, tables in {**_controller_tables(), **_no_alloc_tables()}.items():
        write_tables(d / name, tables)
    write_tables(d / "no_alloc_preview32.lqt", _no_alloc_tables()["no_alloc_preview.lqt"],
                 dtype="float32")
    write_tables(d / "no_alloc_compact.lqt", _no_alloc_compact(), compact=True)
    write_tables(d / "no_alloc_constrained32.lqt",
                 _no_alloc_tables()["no_alloc_constrained.lqt"], dtype="float32")
    return d


@pytest.mark.parametrize("name", CPP_TESTS)
def test_cpp_unit(sanitizer_build: Path, table_fixtures: Path, name: str):
    env = {**SANITIZER_ENV, "LQTRACK_TABLE_FIXTURES": str(table_fixtures)}
    proc = subprocess.run([str(sanitizer_build / name)], capture_output=True, text=True,
                          env=env, timeout=300)
    assert proc.returncode == 0, f"{name} failed:\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}"


def test_there_are_cpp_tests():
    assert CPP_TESTS, "cpp/tests holds no test sources"

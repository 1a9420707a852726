"""The controller's lanes tick (cpp/core controller.cpp, tick_lanes: one-input, one-output axes
over padded lanes) against its general tick, which the same run takes when the watchdog is on.
With a watchdog limit no error reaches, the two must give the same log bit for bit: every
law shape the lanes tick serves (P law, state feedback with 2 and 3 states, constant and
per-sample gains, float32), and every exit from it to the general steps (stale and bad samples,
each fault reaction, the end of the table, saturation, the delayed output)."""

from __future__ import annotations

import numpy as np
import pytest

from lqtrack import _runtime
from lqtrack.tables import Tables, write_tables

T, N = 0.01, 400


def _reference(J: int) -> np.ndarray:
    t = np.arange(N) * T
    return np.stack([0.3 * np.sin(2 * np.pi * t * (j + 1) / 2.0) + 0.05 * j for j in range(J)], 1)


def _tables(J: int, n: int, per_sample: bool, law: str) -> Tables:
    rng = np.random.default_rng(J * 10 + n)
    g = {1: [-18.5], 2: [-30.0, -8.0], 3: [-18.5, -0.05, -1e-4]}[n]
    Ng = N if per_sample else 1
    G = np.tile(np.array(g), (Ng, J, 1, 1)) * (1 + 0.01 * rng.standard_normal((Ng, J, 1, n)))
    r = _reference(J)
    # y_opt (the watchdog's) and x_opt: the reference, and its state at rest
    x_opt = np.zeros((N, J, n))
    x_opt[:, :, 0] = r
    return Tables(law=law, T=T, t0=0.25, G=G, F=np.full((J, 1, 1), -g[0]),
                  Kv=np.full((J, 1, 1), 0.5), r=r[:, :, None],
                  u_ff=0.01 * rng.standard_normal((N, J, 1)), h=np.zeros((N, J, n)),
                  x_opt=x_opt, y_opt=r[:, :, None], u_opt=np.zeros((N, J, 1)))


SHAPES = {  # law, axes, feedback values per axis, per-sample gains, plant section
    "p_6_joints": ("p_feedback", 6, 1, False, 'kind = "hydraulic"\n'),
    "p_1_joint": ("p_feedback", 1, 1, False, 'kind = "hydraulic"\n'),
    "lq_3_states_6_joints": ("lq_discrete", 6, 3, True, 'kind = "hydraulic"\nsense = "state"\n'),
    "lq_3_states_constant_G": ("lq_discrete", 5, 3, False, 'kind = "hydraulic"\nsense = "state"\n'),
    "lq_2_states_8_axes": ("lq_discrete", 8, 2, True,
                           'kind = "double_integrator"\nsense = "state"\n'),
    "lq_1_state_D_2": ("lq_discrete", 3, 1, False, 'kind = "lti"\nsense = "state"\n'
                       "A = [[-1.0]]\nB = [[1.0]]\nD = [[2.0]]\n"),
}

CARD = "noise_std = 1e-4\nadc_quantum = 1e-5\nseed = 3\n"
RUNS = {  # card additions, controller, faults
    "clean_repeat": ("", 'at_end = "repeat"\n', ""),
    "hold_end_delay": ("", 'delay = true\nat_end = "hold"\n', ""),
    "stop_end": ("", 'at_end = "stop"\n', 'post_fault_time = 0.2\n'),
    "stale_tolerated_then_nan_hold": (
        '[[card.fault]]\nkind = "stale"\ntick = 50\nticks = 2\n'
        '[[card.fault]]\nkind = "nan"\ntick = 120\nticks = 3\nchannel = 0\n',
        "delay = true\n", 'reaction = "hold"\ndropout_limit = 2\npost_fault_time = 1.0\n'),
    "dropout_stop": ('[[card.fault]]\nkind = "stale"\ntick = 70\nticks = 4\n', "",
                     'reaction = "stop"\npost_fault_time = 1.0\n'),
    "sensor_limit_zero": ('[[card.fault]]\nkind = "value"\ntick = 90\nvalue = 1e5\n', "",
                          'sensor_limit = 1e4\nreaction = "zero"\npost_fault_time = 0.3\n'),
    "saturation_stop": ("", "u_max = 0.4\n", 'saturation_time = 0.05\npost_fault_time = 0.5\n'),
}


def _run(table, plant: str, ticks: int) -> dict[str, np.ndarray]:
    h = _runtime.Hil(table, plant_text=plant)
    log = h.run(ticks=ticks)
    return {**log, "status": np.array([repr(sorted(h.status.items()))], dtype=object)}


@pytest.fixture(scope="module")
def table_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    d = tmp_path_factory.mktemp("lanes")
    files = {}
    for name, (law, J, n, per_sample, _) in SHAPES.items():
        tables = _tables(J, n, per_sample, law)
        files[name] = d / f"{name}.lqt"
        write_tables(files[name], tables)
        files[name + "32"] = d / f"{name}32.lqt"
        write_tables(files[name + "32"], tables, dtype="float32")
    return files


@pytest.mark.parametrize("run", RUNS)
@pytest.mark.parametrize("shape", SHAPES)
def test_lanes_tick_equals_general_tick(table_files, shape, run):
    card, controller, faults = RUNS[run]
    _, J, _, _, plant = SHAPES[shape]
    for dtype in ("", "32"):
        text = (f"[plant]\n{plant}axes = {J}\n[card]\n{CARD}{card}"
                f"[controller]\nrate_hz = 100.0\n{controller}[faults]\n{faults}")
        lanes = _run(table_files[shape + dtype], text, 2 * N)
        general = _run(table_files[shape + dtype], text + "watchdog_limit = 1e300\n", 2 * N)
        assert lanes.keys() == general.keys()
        assert len(lanes["tick"]) > 50
        for col, v in lanes.items():
            w = general[col]
            same = (v == w).all() if v.dtype == object else np.array_equal(v.view(np.int64),
                                                                           w.view(np.int64))
            assert same, f"{shape}{dtype} {run}: column {col} differs"

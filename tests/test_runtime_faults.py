"""Each runtime fault of docs/faults.md, injected through the emulated I/O card (PLANT.toml
[[card.fault]] / [[card.stall]]), run through the executable: exit status 3, the one-line
reason, the fault tick and reaction in the log, and the reaction's effect on the plant."""

from __future__ import annotations

import numpy as np
import pytest

from lqtrack.errors import RuntimeFault
from lqtrack.run.runner import read_log, run_controller
from runtime_support import (
    T,
    hydraulic_toml,
    p_tables,
    plant_file,
    ramp,
    single_integrator_toml,
    write,
)

SENSOR, DROPOUT, WATCHDOG, SATURATION, END, OVERRUN, NONFINITE = range(300, 307)
ZERO, HOLD, STOP = 1, 2, 3
KP = 10.0


def faulted_run(tmp_path, tables, toml_text, **kw):
    """Run through the executable, expecting a fault: (log, message)."""
    plant = plant_file(tmp_path / "plant.toml", toml_text)
    log = tmp_path / "log.csv"
    with pytest.raises(RuntimeFault) as info:
        run_controller(tables, plant, log, **kw)
    assert info.value.returncode == 3
    assert log.exists(), "a faulted run keeps its (complete) log"
    return read_log(log), str(info.value)


def assert_fault_rows(log, tick, status, reaction, post_ticks):
    """Rows before `tick` normal, from `tick` on the fault and reaction, post_ticks more rows."""
    assert np.all(log["fault_code"][:tick] == 0) and np.all(log["reaction"][:tick] == 0)
    assert np.all(log["fault_code"][tick:] == status)
    assert np.all(log["reaction"][tick:] == reaction)
    assert log["tick"][-1] == tick + post_ticks
    assert np.array_equal(log["tick"], np.arange(tick + post_ticks + 1))


def test_sensor_nan_zero_reaction(tmp_path):
    tables = write(tmp_path / "p.lqt", p_tables(ramp(200, 0.5, 0.2), KP))
    text = single_integrator_toml(
        faults='sensor_reaction = "zero"',
        card='[[card.fault]]\nkind = "nan"\ntick = 80\nchannel = 0\n')
    log, msg = faulted_run(tmp_path, tables, text)
    assert msg.startswith("fault at tick 80 (t = 0.800000 s): sensor fault")
    assert msg.endswith("reaction: zero")
    assert_fault_rows(log, 80, SENSOR, ZERO, 50)  # post_fault_time 0.5 s by default
    assert np.isnan(log["y0"][80])
    assert np.all(log["u0"][80:] == 0.0)
    # Zero valve signal on the integrator: it stops where it was.
    assert np.all(log["ytrue0"][81:] == log["ytrue0"][80])


def test_out_of_range_sensor_hold_reaction(tmp_path):
    tables = write(tmp_path / "p.lqt", p_tables(ramp(200, 0.5, 0.2), KP))
    text = hydraulic_toml(
        faults='sensor_reaction = "hold"\nsensor_limit = 10.0\npost_fault_time = 3.0',
        card='[[card.fault]]\nkind = "value"\nvalue = 50.0\ntick = 90\n')
    log, msg = faulted_run(tmp_path, tables, text, duration=5.0)
    assert "fault at tick 90 " in msg and "input channel 0 = 50" in msg
    assert_fault_rows(log, 90, SENSOR, HOLD, 300)
    y_hold = log["y0"][89]  # the last valid measurement
    assert log["u0"][90] == 0.0  # nothing to regulate against on the bad sample
    assert np.all(log["r0"][90:] == y_hold)
    np.testing.assert_array_equal(log["u0"][91:], -KP * (log["y0"][91:] - y_hold))
    assert np.all(log["uff0"][90:] == 0.0)
    # The P loop on the integrating hydraulic joint settles on the held position.
    assert abs(log["ytrue0"][-1] - y_hold) < 1e-9


def test_dropout_stop_reaction(tmp_path):
    slope, decel = 0.5, 2.0
    tables = write(tmp_path / "p.lqt", p_tables(ramp(300, slope, 0.2), KP))
    text = single_integrator_toml(
        controller=f"stop_decel = {decel}",
        faults='dropout_limit = 2\ndropout_reaction = "stop"\npost_fault_time = 2.0',
        card='[[card.fault]]\nkind = "stale"\ntick = 100\nticks = 5\n')
    log, msg = faulted_run(tmp_path, tables, text, duration=4.0)
    assert "fault at tick 102 " in msg and "sensor dropout" in msg and "3 consecutive" in msg
    assert_fault_rows(log, 102, DROPOUT, STOP, 200)
    r = log["r0"]
    # The reference leaves the ramp with its velocity and decelerates at stop_decel to rest.
    v = np.diff(r[101:]) / T
    expect = np.maximum(slope - decel * T * np.arange(1, len(v) + 1), 0.0)
    np.testing.assert_allclose(v, expect, rtol=0, atol=1e-9)
    stop_at = r[-1]
    assert stop_at > r[101]
    assert abs(log["ytrue0"][-1] - stop_at) < 1e-6  # feedback brings the plant to rest there
    assert np.all(log["uff0"][102:] == 0.0)


def test_watchdog_against_the_predicted_trajectory(tmp_path):
    K = 1.0
    r = ramp(300, 0.5, 0.2)
    # The predicted trajectory of this loop, simulated here: ZOH single integrator (39) under
    # the P law (44), z_{k+1} = z_k + K T Kp (r_k - z_k).
    z = np.zeros(len(r))
    for k in range(len(r) - 1):
        z[k + 1] = z[k] + K * T * KP * (r[k] - z[k])
    tables = write(tmp_path / "p.lqt", p_tables(r, KP, y_opt=z))
    text = single_integrator_toml(
        K=K, faults="watchdog_limit = 0.1",
        card='[[card.fault]]\nkind = "offset"\nvalue = 0.2\ntick = 120\nticks = 10\n')
    log, msg = faulted_run(tmp_path, tables, text)
    assert "fault at tick 120 " in msg and "watchdog" in msg and "reaction: stop" in msg
    assert_fault_rows(log, 120, WATCHDOG, STOP, 50)
    # Until then the run follows the prediction to rounding.
    np.testing.assert_allclose(log["y0"][:120], z[:120], rtol=0, atol=1e-12)


def test_watchdog_needs_the_trajectory(tmp_path):
    tables = write(tmp_path / "p.lqt", p_tables(ramp(50, 0.5), KP))
    text = single_integrator_toml(faults="watchdog_limit = 0.1")
    plant = plant_file(tmp_path / "plant.toml", text)
    with pytest.raises(RuntimeFault) as info:
        run_controller(tables, plant, tmp_path / "log.csv")
    assert info.value.returncode == 2
    assert "trajectory" in str(info.value)
    assert not (tmp_path / "log.csv").exists()


def test_saturation_longer_than_the_limit(tmp_path):
    r = np.where(np.arange(200) >= 50, 1.0, 0.0)  # a step: u = Kp e = 10 >> u_max
    tables = write(tmp_path / "p.lqt", p_tables(r, KP))
    text = single_integrator_toml(
        controller="u_max = 0.3",
        faults='saturation_time = 0.155\nsaturation_reaction = "zero"\npost_fault_time = 0.2')
    log, msg = faulted_run(tmp_path, tables, text)
    # Limited from tick 50; 16 ticks = 0.16 s > 0.155 s: the fault is at tick 65.
    assert "fault at tick 65 " in msg and "saturated" in msg
    assert_fault_rows(log, 65, SATURATION, ZERO, 20)
    assert np.all(log["u0"][50:66] == 0.3)
    assert np.all(log["u0"][66:] == 0.0)


def test_end_of_tables_controlled_stop(tmp_path):
    slope = 0.5
    tables = write(tmp_path / "p.lqt", p_tables(ramp(200, slope, 0.2), KP))
    text = single_integrator_toml(controller='at_end = "stop"\nstop_decel = 5.0',
                                  faults="post_fault_time = 0.4")
    log, msg = faulted_run(tmp_path, tables, text, duration=5.0)
    assert "fault at tick 200 (t = 2.000000 s): end of tables reached" in msg
    assert_fault_rows(log, 200, END, STOP, 40)
    v = np.diff(log["r0"][199:]) / T
    expect = np.maximum(slope - 5.0 * T * np.arange(1, len(v) + 1), 0.0)
    np.testing.assert_allclose(v, expect, rtol=0, atol=1e-9)


def test_end_of_tables_within_duration_is_clean(tmp_path):
    tables = write(tmp_path / "p.lqt", p_tables(ramp(200, 0.5, 0.2), KP))
    text = single_integrator_toml(controller='at_end = "stop"')
    plant = plant_file(tmp_path / "plant.toml", text)
    run_controller(tables, plant, tmp_path / "log.csv")  # default duration: the table's rows
    assert np.all(read_log(tmp_path / "log.csv")["fault_code"] == 0)


def test_overrun_in_realtime(tmp_path):
    tables = write(tmp_path / "p.lqt", p_tables(ramp(60, 0.5), KP))
    # A 0.2 s bus stall at tick 20 makes that tick and the ~20 catching up after it miss their
    # deadlines. Three misses are tolerated (a loaded test machine may miss one on its own).
    text = single_integrator_toml(
        faults='overrun_reaction = "hold"\noverrun_limit = 3\npost_fault_time = 0.1',
        card="[[card.stall]]\ntick = 20\nseconds = 0.2\n")
    log, msg = faulted_run(tmp_path, tables, text, realtime=True)
    assert "tick deadline missed (4 missed deadlines (limit 3))" in msg
    tick = int(msg.split()[3])
    assert 21 <= tick <= 24  # the fourth miss: the stalled tick or one catching up
    assert_fault_rows(log, tick, OVERRUN, HOLD, 10)


def test_stall_is_ignored_in_batch_mode(tmp_path):
    tables = write(tmp_path / "p.lqt", p_tables(ramp(60, 0.5), KP))
    plant = plant_file(tmp_path / "plant.toml", single_integrator_toml(
        card="[[card.stall]]\ntick = 20\nseconds = 5.0\n"))
    run_controller(tables, plant, tmp_path / "log.csv")  # no deadline, no wait, no fault


def test_non_finite_control_is_never_written(tmp_path):
    # u = -Kp y + Kp r with Kp = 1e308, y = -1, r = 2: 1e308 + 2e308 overflows to inf.
    tables = write(tmp_path / "p.lqt", p_tables(np.full(100, 2.0), 1e308))
    text = ("[plant]\nkind = \"single_integrator\"\nx0 = [-1.0]\n"
            "[controller]\nrate_hz = 100.0\n[faults]\npost_fault_time = 0.05\n")
    log, msg = faulted_run(tmp_path, tables, text)
    assert msg.startswith("fault at tick 0 (t = 0.000000 s): computed control not finite")
    assert_fault_rows(log, 0, NONFINITE, ZERO, 5)
    assert np.all(log["u0"] == 0.0)
    assert np.all(log["ytrue0"] == -1.0)  # nothing non-finite ever reached the plant


def test_post_fault_time_zero_ends_at_the_fault_tick(tmp_path):
    tables = write(tmp_path / "p.lqt", p_tables(ramp(200, 0.5, 0.2), KP))
    text = single_integrator_toml(faults="post_fault_time = 0.0",
                                  card='[[card.fault]]\nkind = "inf"\ntick = 33\n')
    log, _ = faulted_run(tmp_path, tables, text)
    assert_fault_rows(log, 33, SENSOR, STOP, 0)

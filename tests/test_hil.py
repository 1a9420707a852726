"""The HIL loop through the bindings and the executable. Expected values come from the paper's
closed forms ((45): the P servo's ramp error rdot / (K Kp); (46) removes it) and from physics
(a computed-torque arm at rest holds against gravity with exactly the gravity torque)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from lqtrack import _runtime
from lqtrack.errors import RuntimeFault
from lqtrack.run.runner import read_log, run_controller
from lqtrack.tables import Tables, write_tables
from runtime_support import T, hydraulic_toml, p_tables, plant_file, ramp, write


@pytest.mark.parametrize("delay", [False, True])
def test_p_servo_ramp_error_is_rdot_over_K_Kp(tmp_path, delay):
    K, Kp, slope = 1.5, 8.0, 0.5
    tables = write(tmp_path / "p.lqt", p_tables(ramp(600, slope, 0.5), Kp))
    plant = plant_file(tmp_path / "plant.toml",
                       hydraulic_toml(K=K, controller=f"delay = {str(delay).lower()}"))
    log = _runtime.Hil(tables, plant).run()
    e = log["r0"] - log["ytrue0"]
    # Steady state of the sampled loop, whatever the delay: the valve signal settles at
    # rdot / K, so e = rdot / (K Kp)  (45).
    assert e[-1] == pytest.approx(slope / (K * Kp), rel=1e-9)
    assert np.all(log["fault_code"] == 0)


def test_velocity_feedforward_removes_the_ramp_error(tmp_path):
    K, Kp, slope = 1.5, 8.0, 0.5
    tables = write(tmp_path / "pv.lqt", p_tables(ramp(600, slope, 0.5), Kp, Kv=1.0 / K))
    plant = plant_file(tmp_path / "plant.toml", hydraulic_toml(K=K))
    log = _runtime.Hil(tables, plant).run()
    # (46): v = Kp e + rdot / K with rdot by finite difference, exact on a ramp.
    assert abs(log["r0"][-1] - log["ytrue0"][-1]) < 1e-9
    assert log["u0"][-1] == pytest.approx(slope / K, rel=1e-9)


def test_time_column_is_t0_plus_k_T_and_repeat_is_periodic(tmp_path):
    N = 200
    t = np.arange(N) * T
    tri = 0.2 * (1.0 - np.abs(2.0 * t / (N * T) - 1.0))  # one triangle period: cyclic
    t0 = 12.345
    tables = write(tmp_path / "tri.lqt", p_tables(tri, 10.0, t0=t0))
    plant = plant_file(tmp_path / "plant.toml", hydraulic_toml(controller='at_end = "repeat"'))
    log = _runtime.Hil(tables, plant).run(ticks=4 * N)
    k = np.arange(4 * N)
    assert np.array_equal(log["t"], t0 + k * T)  # bit for bit: from the integer tick
    assert np.array_equal(log["r0"], np.tile(tri, 4))
    e = log["r0"] - log["ytrue0"]
    # A stable loop under a periodic input settles to a periodic response.
    np.testing.assert_allclose(e[3 * N:], e[2 * N:3 * N], rtol=0, atol=1e-9)


def test_hold_at_end_settles_on_the_last_reference(tmp_path):
    r = ramp(300, 0.4, 0.2)
    tables = write(tmp_path / "p.lqt", p_tables(r, 10.0))
    plant = plant_file(tmp_path / "plant.toml", hydraulic_toml(controller='at_end = "hold"'))
    log = _runtime.Hil(tables, plant).run(duration=8.0)
    assert len(log["t"]) == 800
    assert np.all(log["r0"][300:] == r[-1])
    # The integrating plant under P feedback has no error on a constant reference.
    assert abs(log["ytrue0"][-1] - r[-1]) < 1e-9
    assert np.all(log["fault_code"] == 0)


@pytest.mark.parametrize("fault", [False, True])
def test_bindings_and_executable_write_identical_logs(tmp_path, fault):
    r = np.stack([ramp(250, 0.5, 0.3), ramp(250, -0.3, 0.6)], axis=1)
    tables = write(tmp_path / "two.lqt", p_tables(r, 12.0, Kv=1.0))
    inject = '[[card.fault]]\nkind = "stale"\ntick = 120\nticks = 3\n' if fault else ""
    plant = plant_file(tmp_path / "plant.toml", hydraulic_toml(
        axes=2, omega_h=70.0, card="adc_quantum = 1e-4\nnoise_std = 2e-4\nseed = 42\n"
        "dac_min = -5.0\ndac_max = 5.0\ndac_bits = 12\n" + inject,
        controller="delay = true\nu_max = 4.0", faults='reaction = "stop"'))
    hil = _runtime.Hil(tables, plant)
    arrays = hil.run(log=tmp_path / "bindings.csv")
    if fault:
        with pytest.raises(RuntimeFault, match="fault at tick 120 ") as info:
            run_controller(tables, plant, tmp_path / "exe.csv")
        assert info.value.returncode == 3
        assert str(info.value) == hil.fault
    else:
        run_controller(tables, plant, tmp_path / "exe.csv")
    assert (tmp_path / "bindings.csv").read_bytes() == (tmp_path / "exe.csv").read_bytes()
    from_exe = read_log(tmp_path / "exe.csv")
    assert list(from_exe) == hil.columns
    for name, col in from_exe.items():
        assert np.array_equal(col, arrays[name]), name
    assert np.any(arrays["y0"] != arrays["ytrue0"])  # the card's noise and quantisation acted


def test_step_gives_the_rows_of_run(tmp_path):
    tables = write(tmp_path / "p.lqt", p_tables(ramp(100, 0.5, 0.1), 8.0))
    plant = plant_file(tmp_path / "plant.toml",
                       hydraulic_toml(card="noise_std = 1e-3\nseed = 5"))
    whole = _runtime.Hil(tables, plant).run()
    stepped = _runtime.Hil(tables, plant)
    stepped.step(37)
    assert stepped.tick == 37
    row = stepped.row
    assert np.array_equal(row, np.array([whole[c][36] for c in stepped.columns]))


def test_computed_torque_arm_holds_against_gravity(tmp_path):
    l1, l2, m1, m2, lc1, lc2, I1, I2, g = 1.0, 0.8, 2.0, 1.2, 0.5, 0.4, 0.17, 0.064, 9.81
    q0 = np.array([0.3, 1.1])
    tip = np.array([l1 * math.cos(q0[0]) + l2 * math.cos(q0.sum()),
                    l1 * math.sin(q0[0]) + l2 * math.sin(q0.sum())])
    N = 100
    g1, g2 = -100.0, -math.sqrt(2.0 * 100.0)  # (26)-(27) with t_f -> inf, q11 = 1e4, p = 1
    tables = Tables(law="computed_torque", T=T, t0=0.0,
                    G=np.array([[[[g1, g2]], [[g1, g2]]]]), F=np.full((2, 1, 1), -g1),
                    Kv=np.zeros((2, 1, 1)), r=np.tile(tip, (N, 1))[:, :, None],
                    u_ff=np.zeros((N, 2, 1)), h=np.zeros((N, 2, 2)),
                    model=np.array([l1, l2, m1, m2, lc1, lc2, I1, I2, g]))
    write_tables(tmp_path / "ct.lqt", tables)
    plant = plant_file(tmp_path / "arm.toml", (
        f"[plant]\nkind = \"two_link_arm\"\nl1 = {l1}\nl2 = {l2}\nm1 = {m1}\nm2 = {m2}\n"
        f"lc1 = {lc1}\nlc2 = {lc2}\nI1 = {I1}\nI2 = {I2}\ng = {g}\nq0 = [{q0[0]}, {q0[1]}]\n"
        "[controller]\nrate_hz = 100.0\n"))
    log = _runtime.Hil(tmp_path / "ct.lqt", plant).run()
    # Gravity torque of the two-link arm, V = g (m1 lc1 s1 + m2 (l1 s1 + lc2 s12)).
    tau1 = g * ((m1 * lc1 + m2 * l1) * math.cos(q0[0]) + m2 * lc2 * math.cos(q0.sum()))
    tau2 = g * m2 * lc2 * math.cos(q0.sum())
    assert np.abs(log["q0"] - q0[0]).max() < 1e-9
    assert np.abs(log["q1"] - q0[1]).max() < 1e-9
    np.testing.assert_allclose(log["tau0"], tau1, rtol=1e-9)
    np.testing.assert_allclose(log["tau1"], tau2, rtol=1e-9)
    np.testing.assert_allclose(log["ytrue0"], tip[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(log["ytrue1"], tip[1], rtol=0, atol=1e-9)


def test_stats_interval_prints_the_ramp_error(tmp_path):
    K, Kp, slope = 2.0, 10.0, 0.5
    tables = write(tmp_path / "p.lqt", p_tables(ramp(1000, slope, 0.0), Kp))
    plant = plant_file(tmp_path / "plant.toml", hydraulic_toml(K=K))
    proc = run_controller(tables, plant, None, extra=("--stats-interval", "2.5"))
    lines = [json.loads(s) for s in proc.stdout.splitlines()]
    assert [s["ticks"] for s in lines] == [250, 250, 250, 250]
    last = lines[-1]
    assert last["t_end"] == pytest.approx(9.99, abs=1e-12)
    # In steady state the error is the constant (45) on every tick of the interval.
    assert last["rms_error"][0] == pytest.approx(slope / (K * Kp), rel=1e-9)
    assert last["max_error"][0] == pytest.approx(slope / (K * Kp), rel=1e-9)
    assert last["max_abs_u"][0] == pytest.approx(slope / K, rel=1e-9)


def test_realtime_paces_the_ticks(tmp_path):
    tables = write(tmp_path / "p.lqt", p_tables(ramp(25, 0.5), 8.0))
    # A loaded test machine may miss a deadline: tolerate them here (the overrun fault has
    # its own test), this test is about pacing.
    plant = plant_file(tmp_path / "plant.toml", hydraulic_toml(faults="overrun_limit = 1000"))
    hil = _runtime.Hil(tables, plant)
    hil.run(realtime=True)
    rt = hil.realtime
    assert rt["ticks"] == 25
    assert rt["wall_seconds"] >= 24 * T  # 25 deadlines T apart
    assert 0.0 <= rt["jitter_median_s"] and rt["jitter_median_s"] <= rt["jitter_max_s"] + 1e-6
    proc = run_controller(tables, plant, tmp_path / "rt.csv", realtime=True)
    report = json.loads(proc.stderr.strip().splitlines()[-1])["realtime"]
    assert report["ticks"] == 25 and report["missed_deadlines"] >= 0
    assert len(read_log(tmp_path / "rt.csv")["t"]) == 25


# ------------------------------------------------------------------ --realtime: the writer thread

F_SETPIPE_SZ = 1031  # fcntl.F_SETPIPE_SZ (Linux), named in Python 3.10+ only on some builds


def slow_stdout_run(tmp_path, *flags: str, hold: float = 1.0):
    """--realtime, 2 s, a statistics line per tick to a 4 KiB pipe nobody reads for `hold`
    seconds (it fills after ~25 lines, then every write of the writer blocks), then drained.
    Returns (exit code, stdout lines, stderr lines, log path)."""
    import fcntl
    import os
    import subprocess
    import time

    from lqtrack.run.runner import find_controller

    tables = write(tmp_path / "p.lqt", p_tables(ramp(200, 0.5), 8.0))
    plant = plant_file(tmp_path / "plant.toml", hydraulic_toml(faults="overrun_limit = 1000"))
    log = tmp_path / "rt.csv"
    r, w = os.pipe()
    fcntl.fcntl(w, F_SETPIPE_SZ, 4096)
    def realtime_priority():
        # As a deployed controller runs (where permitted): the other processes of a loaded
        # test machine then cannot take its deadlines, only the writer could.
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        except OSError:
            pass

    with open(tmp_path / "stderr.txt", "w") as err:
        proc = subprocess.Popen([str(find_controller()), "--tables", str(tables), "--plant",
                                 str(plant), "--log", str(log), "--realtime",
                                 "--stats-interval", "0.01", *flags], stdout=w, stderr=err,
                                preexec_fn=realtime_priority)
    os.close(w)
    time.sleep(hold)
    with os.fdopen(r, "rb") as out:
        data = out.read()
    proc.wait(timeout=30)
    return (proc.returncode, data.decode().splitlines(),
            (tmp_path / "stderr.txt").read_text().splitlines(), log)


def test_a_slow_stdout_does_not_delay_the_deadlines(tmp_path):
    code, lines, err, log = slow_stdout_run(tmp_path)
    assert code == 0, err
    report = json.loads(err[-1])["realtime"]
    # The writer was blocked for ~0.75 s (75 ticks) while the control thread went on.
    assert report["writer_backlog_max"] >= 50, report
    assert report["missed_deadlines"] == 0, report
    assert report["ticks"] == 200
    stats = [json.loads(s) for s in lines]
    assert [s["ticks"] for s in stats] == [1] * 200
    assert [s["t_start"] for s in stats] == [k * T for k in range(200)]
    got = read_log(log)
    assert np.array_equal(got["tick"], np.arange(200)) and got.truncated is None


def test_a_full_ring_ends_the_run_as_an_io_error(tmp_path):
    # --log-buffer 0.1: 10 rows; the writer is stuck far longer than that.
    code, _, err, log = slow_stdout_run(tmp_path, "--log-buffer", "0.1")
    assert code == 4, err
    assert json.loads(err[0])["realtime"]["ticks"] < 200
    assert len(err) == 2 and err[1].startswith(
        "lqtrack-controller: the log writer fell more than 10 rows behind at tick "), err
    assert err[1].endswith(" (--log-buffer): the log or stdout cannot keep up; run stopped")
    assert not log.exists()
    assert [p.name for p in tmp_path.iterdir() if ".lqtrack-tmp." in p.name] == []


def test_a_signal_ends_a_run_whose_writer_is_stuck(tmp_path):
    """Nobody reads stdout: the writer thread is blocked in a write. SIGTERM still ends the run
    within the 2 s it may take to drain, as exit 143; its log, missing rows, is removed."""
    import fcntl
    import os
    import signal
    import subprocess
    import time

    from lqtrack.run.runner import find_controller

    tables = write(tmp_path / "p.lqt", p_tables(ramp(200, 0.5), 8.0))
    plant = plant_file(tmp_path / "plant.toml", hydraulic_toml(faults="overrun_limit = 1000"))
    log = tmp_path / "rt.csv"
    r, w = os.pipe()
    fcntl.fcntl(w, F_SETPIPE_SZ, 4096)
    proc = subprocess.Popen([str(find_controller()), "--tables", str(tables), "--plant",
                             str(plant), "--log", str(log), "--realtime", "--duration", "60",
                             "--stats-interval", "0.01"], stdout=w, stderr=subprocess.PIPE,
                            text=True)
    os.close(w)
    time.sleep(0.6)  # the pipe is full after ~0.25 s
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=10)  # without reading stdout
    took = time.monotonic() - t0
    os.close(r)
    err = proc.stderr.read().splitlines()
    assert proc.returncode == 143, err
    assert 1.5 < took < 5.0, took
    assert err[-1].startswith("lqtrack-controller: the log writer could not write its last rows "
                              "within 2 s of the signal"), err
    assert not log.exists()
    assert [p.name for p in tmp_path.iterdir() if ".lqtrack-tmp." in p.name] == []

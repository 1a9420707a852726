"""Safe states are safe (issue 11 A): zero, hold and stop, for a fault at tick 0, mid-run, at
the last table row, as a dropout and right after a tolerated stale run, with and without the
one-sample delay, run through the real `lqtrack-controller` against the emulated hydraulic
joint (7)-(9). The assertions are on the TRUE joint position (the log's ytrue0) and their
bounds come from the plant: the joint's state at the fault is rebuilt here from the logged
valve signals with an independent ZOH of (7)-(9) (checked against ytrue0 up to the fault), and
its valve-closed coast from that state is the physical distance it needs to stop."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from lqtrack.errors import RuntimeFault
from lqtrack.model.plants import hydraulic
from lqtrack.run.runner import read_log, run_controller
from runtime_support import T, hydraulic_toml, p_tables, plant_file, ramp, write

OMEGA, ZETA, K = 62.8, 0.3, 1.0
KP = 10.0          # K Kp = 10 /s, well inside the continuous bound 2 zeta omega_h = 37.7 /s
Q = 1e-4           # encoder quantum (card.adc_quantum)
X0 = 0.3           # the joint starts at rest at 0.3 rad; the reference ramps from 0
SLOPE, DECEL = 0.5, 5.0
N = 100            # table rows: the last row is tick 99
POST = 1.5         # s in the safe state: long enough to settle

# case: (card faults, extra [faults] keys, fault tick)
CASES = {
    "tick0": ('[[card.fault]]\nkind = "nan"\ntick = 0\nchannel = 0\n', "", 0),
    "mid_run": ('[[card.fault]]\nkind = "nan"\ntick = 30\nchannel = 0\n', "", 30),
    "last_row": ('[[card.fault]]\nkind = "nan"\ntick = 99\nchannel = 0\n', "", N - 1),
    # three stale samples beyond dropout_limit = 2: the third one faults
    "dropout": ('[[card.fault]]\nkind = "stale"\ntick = 30\nticks = 5\n',
                "dropout_limit = 2\n", 32),
    # three stale samples tolerated, then a bad sample: the last valid fresh one is 4 ticks old
    "after_stale_run": ('[[card.fault]]\nkind = "stale"\ntick = 30\nticks = 3\n'
                        '[[card.fault]]\nkind = "nan"\ntick = 33\nchannel = 0\n',
                        "dropout_limit = 3\n", 33),
}
REACTION_CODE = {"zero": 1, "hold": 2, "stop": 3}

_PLANT = hydraulic(OMEGA, ZETA, K)
_M = expm(np.block([[_PLANT.A, _PLANT.B], [np.zeros((1, 4))]]) * T)
AD, BD = _M[:3, :3], _M[:3, 3]
# The valve-closed joint between samples, on a fine grid, for the coast's peak excursion.
SUB = 20
AD_SUB = expm(_PLANT.A * T / SUB)


def coast(state: np.ndarray, ticks: int) -> tuple[np.ndarray, float]:
    """Positions at the next `ticks` samples with the valve closed, and the largest distance
    from the start reached at any time in between."""
    pos = np.empty(ticks)
    s = state.copy()
    peak = 0.0
    for n in range(ticks):
        pos[n] = s[0]
        for _ in range(SUB):
            s = AD_SUB @ s
            peak = max(peak, abs(s[0] - state[0]))
    return pos, peak


def run(tmp_path, case: str, reaction: str, delay: bool):
    card, faults, tick = CASES[case]
    tables = write(tmp_path / "p.lqt", p_tables(ramp(N, SLOPE), KP))
    text = hydraulic_toml(
        f"x0 = [{X0}, 0.0, 0.0]", omega_h=OMEGA, zeta=ZETA, K=K,
        card=f"adc_quantum = {Q}\n{card}",
        controller=f"delay = {'true' if delay else 'false'}\nstop_decel = {DECEL}",
        faults=f'reaction = "{reaction}"\n{faults}post_fault_time = {POST}')
    plant = plant_file(tmp_path / "plant.toml", text)
    with pytest.raises(RuntimeFault) as info:
        run_controller(tables, plant, tmp_path / "log.csv", duration=3.0)
    assert info.value.returncode == 3
    assert f"fault at tick {tick} " in str(info.value), str(info.value)
    log = read_log(tmp_path / "log.csv")
    assert np.all(log["reaction"][:tick] == 0)
    assert np.all(log["reaction"][tick:] == REACTION_CODE[reaction])
    assert log["tick"][-1] == tick + round(POST / T)
    return log, tick


def state_at(log, tick: int, delay: bool) -> np.ndarray:
    """The joint's state at sample `tick`, from x0 and the valve signals written before it (the
    logged u, one tick later with delay); checked against the logged true position."""
    u = log["u0"]
    s = np.array([X0, 0.0, 0.0])
    for k in range(tick):
        assert abs(s[0] - log["ytrue0"][k]) <= 1e-9
        written = (u[k - 1] if k > 0 else 0.0) if delay else u[k]
        s = AD @ s + BD * written
    assert abs(s[0] - log["ytrue0"][tick]) <= 1e-9
    return s


def stop_end(tick: int) -> float:
    """Where the stop profile comes to rest: from the last normally used reference r(k-1) and its
    velocity (r_{-1} := r_0), braking at DECEL per tick as the controller's profile does."""
    r = ramp(N, SLOPE)
    pos = r[tick - 1]
    speed = (r[tick - 1] - r[tick - 2]) / T if tick >= 2 else 0.0
    while True:
        speed = max(speed - DECEL * T, 0.0)
        if speed == 0.0:
            return pos
        pos += speed * T


@pytest.mark.parametrize("delay", [False, True], ids=["no_delay", "delay"])
@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("reaction", ["zero", "hold", "stop"])
def test_safe_state_keeps_the_joint_where_it_is(tmp_path, reaction, case, delay):
    log, kf = run(tmp_path, case, reaction, delay)
    y = log["ytrue0"]
    after = y[kf:]
    s_f = state_at(log, kf, delay)
    free, peak = coast(s_f, len(after))
    moved = abs(y[kf] - y[kf - 1]) if kf > 0 else 0.0  # the axis' motion over the last tick

    if reaction == "zero":
        # The valve is closed from the fault tick on (with delay too): the joint coasts exactly
        # as the valve-closed plant does from its state at the fault.
        np.testing.assert_allclose(after, free, rtol=0, atol=1e-9)
        assert np.all(log["u0"][kf:] == 0.0)
        assert np.max(np.abs(after - y[kf])) <= Q + peak
    elif reaction == "hold":
        held = log["r0"][-1]
        assert np.all(log["r0"][kf + 3:] == held)
        # The held position is a measurement of the axis no older than one tick, or taken once
        # it coasted with the valve closed: within a quantum of where it was or coasted to.
        assert abs(held - y[kf]) <= Q + peak + moved
        # Braking towards it the joint stays within its coast (plus the one tick it had moved
        # past the held sample) and settles on it to a quantum.
        assert np.max(np.abs(after - y[kf])) <= Q + peak + moved
        assert abs(y[-1] - held) <= Q
    else:
        end = log["r0"][-1]
        if kf == 0:
            # Before any normal tick there is no reference motion to brake: stop holds the
            # axis where it is (the first valid sample, at x0 to a quantum).
            assert abs(end - X0) <= Q / 2
        else:
            assert abs(end - stop_end(kf)) <= 1e-12
        # The joint follows the decelerating profile from where it is to its end, overshooting
        # neither by more than its coast.
        lo, hi = min(y[kf], end) - Q - peak, max(y[kf], end) + Q + peak
        assert np.all((after >= lo) & (after <= hi)), (after.min(), after.max(), lo, hi)
        assert abs(y[-1] - end) <= Q
    assert np.all(log["uff0"][kf:] == 0.0)


def test_the_tick0_hold_of_the_issue_never_drives_the_joint(tmp_path):
    """Issue 11 A as reported: NaN at tick 0, x0 = 0.3, hold. On main the controller commanded
    -Kp * 0.3 from tick 1 on and drove the joint to the reference 0."""
    log, _ = run(tmp_path, "tick0", "hold", False)
    assert log["u0"][0] == 0.0  # nothing valid to regulate against yet
    assert np.all(np.abs(log["u0"]) <= KP * Q)  # at most a quantum of error is ever acted on
    assert np.all(np.abs(log["ytrue0"] - X0) <= Q)

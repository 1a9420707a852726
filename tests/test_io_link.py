"""The I/O link (docs/io-protocol.md): lqtrack-controller --io against lqtrack-plant, and
against hostile peers written here from the protocol document.

- Lockstep over UDP gives the in-process run's log bit for bit.
- Frames lost at 1 % each way give one stale sample per lost frame, never a wrong value.
- More than 10^5 random and mutated datagrams to each end, under ASan and UBSan: no crash, no
  bad frame used, and the counters equal the hostile peer's own tally."""

from __future__ import annotations

import random
import socket
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT, SANITIZER_ENV
from io_link_support import (
    END,
    FRESH,
    INPUTS,
    OUTPUTS,
    LossyProxy,
    PlantProcess,
    counters,
    frame,
    mutants,
    parse,
)
from lqtrack.run.runner import find_controller, read_log
from lqtrack.tables import Tables
from runtime_support import hydraulic_toml, p_tables, plant_file, single_integrator_toml, write

CONTROLLER = find_controller()
PLANT = CONTROLLER.with_name("lqtrack-plant")
N = 600


def _p_tables(J):
    t = np.arange(N) * 0.01
    r = np.stack([0.2 * np.sin(2 * np.pi * 0.5 * t + j) for j in range(J)], axis=1)
    return p_tables(r, Kp=20.0, Kv=1.0)


def _arm_tables():
    """Computed torque (34) on the 2-link arm, the tip on a 5 cm circle, gains (26)-(27)."""
    t = np.arange(N) * 0.01
    r = np.stack([1.2 + 0.05 * np.cos(t), 0.6 + 0.05 * np.sin(t)], axis=1)
    g1, g2 = -100.0, -np.sqrt(200.0)
    return Tables(law="computed_torque", T=0.01, t0=0.0,
                  G=np.array([[[[g1, g2]], [[g1, g2]]]]), F=np.full((2, 1, 1), -g1),
                  Kv=np.zeros((2, 1, 1)), r=r[:, :, None], u_ff=np.zeros((N, 2, 1)),
                  h=np.zeros((N, 2, 2)), model=np.array([1.0, 0.8, 2.0, 1.2, 0.5, 0.4, 0.17,
                                                         0.064, 9.81]))


ARM = ("[plant]\nkind = \"two_link_arm\"\nl1 = 1.0\nl2 = 0.8\nm1 = 2.0\nm2 = 1.2\nlc1 = 0.5\n"
       "lc2 = 0.4\nI1 = 0.17\nI2 = 0.064\ng = 9.81\nq0 = [0.3, 1.1]\n[card]\nnoise_std = 1e-5\n"
       "seed = 4\n[controller]\nrate_hz = 100.0\n")

CASES = {  # name: (tables, PLANT.toml)
    # noise, an encoder quantum and a D/A of 12 bits: the whole card path, seeded
    "hydraulic_card": (lambda: _p_tables(2), lambda: hydraulic_toml(
        axes=2, card="adc_quantum = 1e-4\nnoise_std = 2e-4\nseed = 7\n"
                     "dac_min = -10.0\ndac_max = 10.0\ndac_bits = 12\n")),
    "single_integrator": (lambda: _p_tables(1),
                          lambda: single_integrator_toml(card="noise_std = 1e-3\nseed = 3\n")),
    "two_link_arm": (_arm_tables, lambda: ARM),
}


def _tables(tmp_path, J=1):
    return write(tmp_path / "run.lqt", _p_tables(J))


def _controller(exe, tables, plant, log, *extra, env=None, timeout=120):
    return subprocess.run([str(exe), "--tables", str(tables), "--plant", str(plant), "--log",
                           str(log), *extra], capture_output=True, text=True, env=env,
                          timeout=timeout)


@pytest.mark.parametrize("kind", sorted(CASES))
def test_lockstep_log_is_the_in_process_log_bit_for_bit(tmp_path, kind):
    tables = write(tmp_path / "run.lqt", CASES[kind][0]())
    plant = plant_file(tmp_path / "plant.toml", CASES[kind][1]())
    here = _controller(CONTROLLER, tables, plant, tmp_path / "here.csv")
    assert here.returncode == 0, here.stderr
    server = PlantProcess(PLANT, plant, "--sessions", "2")
    for name in ("there1.csv", "there2.csv"):  # two runs against one plant process
        there = _controller(CONTROLLER, tables, plant, tmp_path / name, "--io", server.url)
        assert there.returncode == 0, there.stderr
        assert (tmp_path / name).read_bytes() == (tmp_path / "here.csv").read_bytes()
        c = counters(there.stderr, "controller")
        assert (c["sent"], c["accepted"], c["timeouts"]) == (N + 1, N, 0)  # + the end frame
    rc, err = server.finish()
    assert rc == 0, err
    p = counters(err, "plant")
    assert (p["accepted"], p["sent"], p["malformed"], p["foreign"]) == (2 * (N + 1), 2 * N, 0, 0)


def test_a_card_faster_than_the_control_rate_exchanges_a_frame_per_card_sample(tmp_path):
    # the 1 kHz card of the estimator laws (law 9: P law at 100 Hz, the filter at 1 kHz)
    text = (ROOT / "examples" / "tr400_estimator.toml").read_text()
    for a, b in (("t_end = 10.0", "t_end = 3.0"), ("periods = 2", "periods = 1"),
                 ("amplitude = 0.5", "amplitude = 0.2")):
        assert a in text
        text = text.replace(a, b)
    job = tmp_path / "est.toml"
    job.write_text(text)
    made = subprocess.run([sys.executable, "-m", "lqtrack.cli", "run", str(job), "-o",
                           str(tmp_path / "out"), "--run", "lq_full"],
                          capture_output=True, text=True, timeout=300)
    assert made.returncode == 0, made.stderr
    tables = tmp_path / "out" / "tr400_estimator-lq_full.lqt"
    plant = tmp_path / "out" / "tr400_estimator-lq_full.plant.toml"
    steps = 10  # card.rate_hz / controller.rate_hz in that PLANT.toml
    assert "rate_hz = 1000.0" in plant.read_text()
    here = _controller(CONTROLLER, tables, plant, tmp_path / "here.csv")
    assert here.returncode == 0, here.stderr
    server = PlantProcess(PLANT, plant, "--sessions", "1")
    there = _controller(CONTROLLER, tables, plant, tmp_path / "there.csv", "--io", server.url)
    assert there.returncode == 0, there.stderr
    assert (tmp_path / "there.csv").read_bytes() == (tmp_path / "here.csv").read_bytes()
    ticks = len(read_log(tmp_path / "here.csv")["tick"])
    c = counters(there.stderr, "controller")
    assert (c["sent"], c["accepted"], c["timeouts"]) == (steps * ticks + 1, steps * ticks, 0)
    rc, err = server.finish()
    assert rc == 0, err


def test_one_percent_frame_loss_is_one_stale_sample_per_lost_frame(tmp_path):
    tables = _tables(tmp_path, 2)
    plant = plant_file(tmp_path / "plant.toml", hydraulic_toml(
        axes=2, card="noise_std = 1e-4\nseed = 5\n", faults="dropout_limit = 4\n"))
    server = PlantProcess(PLANT, plant, "--sessions", "1")
    proxy = LossyProxy(server.port, 0.01, seed=11)
    run = _controller(CONTROLLER, tables, plant, tmp_path / "lossy.csv", "--io",
                      f"udp://127.0.0.1:{proxy.port}", "--io-timeout", "0.25")
    proxy.thread.join(timeout=60)
    assert run.returncode == 0, run.stderr
    server.finish()
    c = counters(run.stderr, "controller")
    lost = proxy.dropped["outputs"] + proxy.dropped["inputs"]
    assert lost > 0  # 1 % of 2 x 600 frames, seeded
    # Each lost frame is one tick without a sample; a reply slower than the timeout (a loaded
    # machine) is one more, and arrives later as out of order.
    assert c["timeouts"] == lost + c["out_of_order"]
    assert c["accepted"] == N - c["timeouts"]
    assert c["malformed"] == c["foreign"] == c["duplicate"] == 0
    log = read_log(tmp_path / "lossy.csv")
    y = np.stack([log[f"y{j}"] for j in range(2)], axis=1)
    u = np.stack([log[f"u{j}"] for j in range(2)], axis=1)
    delivered = {f["tick"]: f["values"] for f in proxy.to_ctl}
    used = 0
    for k in range(N):
        # the sample a tick used is the plant's for that tick, or else the last one (stale)
        if k in delivered and np.array_equal(y[k], delivered[k]):
            used += 1
        else:
            assert k > 0 and np.array_equal(y[k], y[k - 1]), k
    assert used == c["accepted"]
    for f in proxy.to_plant:  # the plant got exactly what the controller wrote a tick earlier
        if f["kind"] == OUTPUTS and f["tick"] > 0:
            assert np.array_equal(f["values"], u[f["tick"] - 1])


# --- hostile peers -----------------------------------------------------------------------------

def test_hostile_plant_never_gets_a_bad_frame_into_the_controller(tmp_path, sanitizer_build):
    exe = sanitizer_build / "lqtrack-controller"
    ticks = 2400
    t = np.arange(ticks) * 0.01
    tables = write(tmp_path / "run.lqt", p_tables(0.1 * np.sin(t)[:, None], Kp=20.0, Kv=1.0))
    plant = plant_file(tmp_path / "plant.toml", hydraulic_toml(faults="dropout_limit = 3\n"))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(30)
    proc = subprocess.Popen([str(exe), "--tables", str(tables), "--plant", str(plant), "--log",
                             str(tmp_path / "log.csv"), "--io",
                             f"udp://127.0.0.1:{sock.getsockname()[1]}", "--io-timeout", "0.2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=SANITIZER_ENV)
    rng = random.Random(2024)
    tally = {k: 0 for k in ("malformed", "foreign", "duplicate", "out_of_order", "timeouts")}
    sent_total, seq, sent_y, history = 0, 0, {}, []
    for k in range(ticks):
        data, ctl = sock.recvfrom(2048)
        f = parse(data)
        assert (f["kind"], f["tick"]) == (OUTPUTS, k)
        session = f["session"]
        y = 1e-3 * k + 1e-6 * rng.random()
        seq += 1
        # the answer, if any: the truth of a hydraulic joint is its output and its 3 states
        good = frame(INPUTS, session, seq, k, [y], [y, y, 0.0, 0.0], flags=FRESH)
        burst = mutants(rng, good, session, seq, k, INPUTS, 1, 4)
        if history:  # a replay of an accepted frame
            burst.append((rng.choice(history), "duplicate"))
        seq += 1  # a frame of another tick, its sequence number above the answer's
        burst.append((frame(INPUTS, session, seq, k - 1, [9.0], [9.0] * 4, flags=FRESH),
                      "out_of_order"))
        rng.shuffle(burst)
        # The answer first (so the controller never waits on the burst), the burst after it
        # (read in the next tick's wait; the counters are cumulative); at the last tick, before.
        answer = k % 50 != 49  # now and then no answer: a timeout, a stale sample
        if answer and k < ticks - 1:
            sock.sendto(good, ctl)
        for dgram, where in burst:
            sock.sendto(dgram, ctl)
            tally[where] += 1
        sent_total += len(burst)
        if not answer:
            tally["timeouts"] += 1
            continue
        if k == ticks - 1:
            sock.sendto(good, ctl)
        history.append(good)
        sent_y[k] = y
    data, _ = sock.recvfrom(2048)
    assert parse(data)["kind"] == END
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err[-3000:]
    assert sent_total > 100_000
    c = counters(err, "controller")
    assert {k: c[k] for k in tally} == tally
    assert c["accepted"] == len(sent_y)
    log = read_log(tmp_path / "log.csv")
    for k in range(ticks):  # the sample of each tick is the good one, or the stale last one
        assert log["y0"][k] == sent_y.get(k, log["y0"][k - 1])


def test_hostile_controller_never_gets_a_bad_frame_into_the_plant(tmp_path, sanitizer_build):
    plant = plant_file(tmp_path / "plant.toml", hydraulic_toml(
        axes=2, card="noise_std = 1e-4\nseed = 9\n", faults="dropout_limit = 3\n"))
    ticks = 2500

    def session(exe, hostile: bool):
        """One session of `ticks` against a fresh plant: the replies' values, the counters."""
        server = PlantProcess(exe, plant, "--sessions", "1", env=SANITIZER_ENV)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(30)
        other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # another sender
        other.bind(("127.0.0.1", 0))
        dest = ("127.0.0.1", server.port)
        rng, urng = random.Random(99), random.Random(5)  # the attack's, the outputs'
        tally = {k: 0 for k in ("malformed", "foreign", "duplicate", "out_of_order")}
        sid, seq, replies, history, sent = 0x1234ABCD, 0, [], [], 0
        for k in range(ticks):
            u = [urng.uniform(-1, 1), urng.uniform(-1, 1)]
            seq += 1
            good = frame(OUTPUTS, sid, seq, k, u)
            if hostile and k > 0:
                burst = mutants(rng, good, sid, seq, k, OUTPUTS, 2, 0)
                burst.append((rng.choice(history), "duplicate"))
                burst.append((frame(OUTPUTS, sid, seq, k - 1, u), "out_of_order"))
                burst.append((frame(OUTPUTS, sid, seq, k + 10, u), "out_of_order"))  # a jump
                burst.append((good, "other sender"))
                rng.shuffle(burst)
                for dgram, where in burst:
                    if where == "other sender":
                        other.sendto(dgram, dest)
                        tally["foreign"] += 1
                    else:
                        sock.sendto(dgram, dest)
                        tally[where] += 1
                sent += len(burst)
            sock.sendto(good, dest)
            history.append(good)
            data, _ = sock.recvfrom(2048)
            f = parse(data)
            assert (f["kind"], f["tick"], f["session"]) == (INPUTS, k, sid)
            replies.append(f["values"] + f["truth"])
        sock.sendto(frame(END, sid, seq + 1, ticks - 1), dest)
        rc, err = server.finish()
        assert rc == 0, err[-3000:]
        return np.array(replies), counters(err, "plant"), tally, sent

    clean, _, _, _ = session(sanitizer_build / "lqtrack-plant", hostile=False)
    attacked, c, tally, sent = session(sanitizer_build / "lqtrack-plant", hostile=True)
    assert sent > 100_000
    assert {k: c[k] for k in tally} == tally
    assert c["accepted"] == ticks + 1
    # every reply is the clean session's: no bad frame moved the plant
    assert np.array_equal(attacked, clean)

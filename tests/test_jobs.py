"""Job files: every key is checked; errors name the file and the key; the hash tracks content."""

from pathlib import Path

import numpy as np
import pytest

from lqtrack.demo import EXPERIMENTS, job_path
from lqtrack.errors import InputError
from lqtrack.job.jobs import load_job, servo_gain
from lqtrack.job.plant_config import plant_toml, valve_gains
from lqtrack.model import plants
from lqtrack.run.pipeline import arm_initial_q, build_reference
from lqtrack.solution.laws import build_tables

MINIMAL = """
[job]
name = "j"
[plant]
kind = "hydraulic"
omega_h = 80.0
zeta = 0.3
K = 0.4
[servo]
bandwidth = 18.5
[reference]
kind = "sawtooth"
amplitude = 0.5
velocity = 0.5
periods = 1
[[run]]
name = "p"
law = "p"
"""


def write(tmp_path: Path, text: str, name: str = "job.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_minimal_job_defaults(tmp_path):
    job = load_job(write(tmp_path, MINIMAL))
    assert job.T == 0.01 and job.unit == "rad"
    assert job.hardware["valve_asymmetry"] == 0.0 and job.hardware["at_end"] == "hold"
    assert job.reference["t_start"] == 1.0
    (run,) = job.runs
    assert run.method == "discrete" and run.hardware == {}
    assert servo_gain(job, run) == pytest.approx(18.5 / 0.4, rel=1e-15)


@pytest.mark.parametrize("edit,key,expected", [
    (("zeta = 0.3", "zeta = -0.3"), "plant.zeta", "a number > 0"),
    (("zeta = 0.3", 'zeta = "0.3"'), "plant.zeta", "a number, got str"),
    (("K = 0.4", "K = 0.4\nKk = 1.0"), "plant.Kk", "unknown key"),
    (('kind = "hydraulic"', 'kind = "pneumatic"'), "plant.kind", "one of"),
    (("periods = 1", "periods = 1.5"), "reference.periods", "an integer"),
    (('law = "p"', 'law = "pid"'), "run[0].law", "one of"),
    (("[servo]\nbandwidth = 18.5", ""), "run[0].Kp", "needs Kp or [servo]"),
    (('name = "p"', 'name = "p q"'), "run[0].name", "a name"),
])
def test_bad_keys_name_file_and_key(tmp_path, edit, key, expected):
    assert edit[0] in MINIMAL
    path = write(tmp_path, MINIMAL.replace(*edit, 1))
    with pytest.raises(InputError) as exc:
        load_job(path)
    msg = str(exc.value)
    assert str(path) in msg and key in msg and expected in msg


def test_unknown_section_and_toml_syntax(tmp_path):
    with pytest.raises(InputError, match=r"\[plantt\]: unknown section"):
        load_job(write(tmp_path, MINIMAL + "\n[plantt]\nx = 1\n"))
    with pytest.raises(InputError, match="invalid TOML"):
        load_job(write(tmp_path, MINIMAL + "\n[job\n"))
    with pytest.raises(InputError, match="cannot read job file"):
        load_job(tmp_path / "missing.toml")


def test_duplicate_run_names_and_run_hardware_keys(tmp_path):
    with pytest.raises(InputError, match=r"run\[1\]\.name: duplicate"):
        load_job(write(tmp_path, MINIMAL + '[[run]]\nname = "p"\nlaw = "p_velff"\n'))
    with pytest.raises(InputError, match=r"run\[1\]\.hardware\.valve_asymmetry: expected a "
                                         r"number <= 0.5"):
        load_job(write(tmp_path, MINIMAL + '[[run]]\nname = "q"\nlaw = "p"\n'
                       '[run.hardware]\nvalve_asymmetry = 0.9\n'))


def test_hardware_keys_must_fit_the_plant(tmp_path):
    with pytest.raises(InputError, match=r"hardware\.torque_limit: only for plant\.kind = "
                                         r"two_link_arm"):
        load_job(write(tmp_path, MINIMAL + "[hardware]\ntorque_limit = 5.0\n"))
    with pytest.raises(InputError, match=r"hardware\.dac_bits = 12 needs hardware\.dac_limit"):
        load_job(write(tmp_path, MINIMAL + "[hardware]\ndac_bits = 12\n"))


def test_law_needs_matching_plant(tmp_path):
    text = MINIMAL.replace('law = "p"', 'law = "computed_torque"')
    with pytest.raises(InputError, match=r"run\[0\]\.law: 'computed_torque' needs plant.kind"):
        load_job(write(tmp_path, text))


def test_hash_ignores_comments_tracks_content(tmp_path):
    a = load_job(write(tmp_path, MINIMAL, "a.toml"))
    b = load_job(write(tmp_path, "# a comment\n" + MINIMAL, "b.toml"))
    c = load_job(write(tmp_path, MINIMAL.replace("zeta = 0.3", "zeta = 0.31"), "c.toml"))
    assert a.hash == b.hash != c.hash and len(a.hash) == 64


def test_csv_reference_relative_path_and_hash(tmp_path):
    (tmp_path / "r.csv").write_text("t,q\n0,0\n1,0.5\n2,0\n")
    text = MINIMAL.replace(
        'kind = "sawtooth"\namplitude = 0.5\nvelocity = 0.5\nperiods = 1',
        'kind = "csv"\npath = "r.csv"')
    job = load_job(write(tmp_path, text))
    assert job.csv_path() == tmp_path / "r.csv"
    h = job.hash
    (tmp_path / "r.csv").write_text("t,q\n0,0\n1,0.6\n2,0\n")
    assert load_job(tmp_path / "job.toml").hash != h  # the CSV's bytes are in the hash
    with pytest.raises(InputError, match=r"reference\.path: cannot read"):
        load_job(write(tmp_path, text.replace("r.csv", "nope.csv"), "k.toml"))


def test_valve_gains_one_sided():
    # Runtime valve: K'(1+a') for v > 0, K'(1-a') for v < 0; wanted: K(1+a), K.
    K, a = 0.4, -0.1
    Kr, ar = valve_gains(K, a)
    assert Kr * (1 + ar) == pytest.approx(K * (1 + a), rel=1e-15)
    assert Kr * (1 - ar) == pytest.approx(K, rel=1e-15)


@pytest.mark.parametrize("name", EXPERIMENTS)
def test_shipped_jobs_load(name):
    job = load_job(job_path(name))
    ref = build_reference(job)
    for run in job.runs:
        tab = build_tables(job, run, ref)
        assert tab.N == ref.N and tab.T == job.T
        assert tab.provenance["job_hash"] == job.hash
        text = plant_toml(job, run, axes=ref.J)
        assert "rate_hz = 100.0" in text


def test_tr400_parameters_are_physical():
    job = load_job(job_path("tr400"))
    p = job.plant
    assert 0.2 < p["zeta"] < 0.7  # the paper's range (§2)
    KKp = job.servo["bandwidth"]
    assert KKp == 18.5
    # Routh: s^3 + 2 zeta wh s^2 + wh^2 s + K Kp wh^2 is stable iff K Kp < 2 zeta wh; margin 2x
    assert 2.0 * KKp < 2 * p["zeta"] * p["omega_h"]
    A = plants.hydraulic(p["omega_h"], p["zeta"], p["K"]).A.copy()
    A[2, 0] = -KKp * p["omega_h"] ** 2  # P loop closed: v = -Kp z1
    assert np.linalg.eigvals(A).real.max() < 0


def test_arm_inverse_kinematics_reaches_path_start():
    job = load_job(job_path("arm"))
    ref = build_reference(job)
    q1, q2 = arm_initial_q(job, ref.r[0])
    l1, l2 = job.plant["l1"], job.plant["l2"]
    tip = np.array([l1 * np.cos(q1) + l2 * np.cos(q1 + q2), l1 * np.sin(q1) + l2 * np.sin(q1 + q2)])
    np.testing.assert_allclose(tip, ref.r[0], rtol=0, atol=1e-12)
    assert q2 > 0
    # away from the singularities q2 = 0, pi on the whole path: |sin q2| >= 0.5
    d2 = np.sum(np.asarray(ref.r) ** 2, axis=1)
    c2 = (d2 - l1**2 - l2**2) / (2 * l1 * l2)
    assert np.sqrt(1 - c2**2).min() > 0.5

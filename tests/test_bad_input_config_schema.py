"""The PLANT.toml schema's configuration-time checks and the tables-match-their-plant check,
through the real lqtrack-controller and the real lqtrack CLI (issue 11 A, B; issue 15 §4).

Every refusal is one line naming the file, line or keys, exit 2, and no log left behind."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lqtrack.run.runner import find_controller
from runtime_support import hydraulic_toml, p_tables, plant_file, ramp, write

EXE = str(find_controller())
LQTRACK = str(Path(sys.executable).with_name("lqtrack"))

JOB = """[job]
name = "j"
T = 0.01
[plant]
kind = "hydraulic"
omega_h = 80.0
zeta = 0.3
K = 0.8
[servo]
bandwidth = 18.5
[hardware]
dac_limit = 10.0
dac_bits = 12
[reference]
kind = "sawtooth"
amplitude = 0.1
velocity = 0.5
periods = 1
t_start = 0.1
[[run]]
name = "p"
law = "p"
"""


def controller(*args: object, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([EXE, *map(str, args)], capture_output=True, text=True, check=False,
                          cwd=cwd)


def cli(*args: object, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([LQTRACK, *map(str, args)], capture_output=True, text=True,
                          check=False, cwd=cwd)


def refused(proc: subprocess.CompletedProcess[str], *parts: str, prefix: str) -> str:
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(prefix), proc.stderr
    assert "Traceback" not in proc.stderr
    for part in parts:
        assert part in lines[0], lines[0]
    return lines[0]


# ---- 11 A: every derived quantity checked when the configuration is read -------------------

DERIVED = [
    # the D/A range overflows: (1e308 - -1e308) / 2^12 = inf (today the card wrote NaN)
    ("dac-range-overflow",
     hydraulic_toml(card="dac_min = -1e308\ndac_max = 1e308\ndac_bits = 12"),
     ("plant.toml:9:", "card.dac_min[0], dac_max[0]", "dac_bits[0] = 12", "inf")),
    # a finite range whose 2^-24 step is denormal
    ("dac-step-denormal",
     hydraulic_toml(card="dac_min = -1e-302\ndac_max = 1e-302\ndac_bits = 24"),
     ("card.dac_min[0], dac_max[0]", "dac_bits[0] = 24", "denormal")),
    ("adc-quantum-denormal", hydraulic_toml(card="adc_quantum = 1e-310"),
     ("plant.toml:9:", "card.adc_quantum[0]", "denormal")),
    ("adc-range-over-quantum",
     hydraulic_toml(card="adc_quantum = 1e-10\nadc_min = -1e300\nadc_max = 1e300"),
     ("card.adc_quantum[0]", "not finite")),
    ("noise-denormal", hydraulic_toml(card="noise_std = 1e-320"),
     ("card.noise_std[0]", "denormal")),
    # omega_h^2 overflows in A and B: the ZOH matrices are not finite
    ("zoh-hydraulic", hydraulic_toml(omega_h=1e300),
     ("plant.toml:4:", "plant.omega_h, zeta, K", "controller.rate_hz = 100", "Ad, Bd")),
    ("zoh-lti", '[plant]\nkind = "lti"\nA = [[1e300, 1e300], [0, 1e300]]\nB = [[0], [1]]\n'
     'D = [[1, 0]]\n[controller]\nrate_hz = 100.0\n', ("plant.A, B", "Ad, Bd")),
    # an unstable plant over T = 1000 s: e^{A T} = e^1000 overflows
    ("zoh-unstable-slow-rate", '[plant]\nkind = "lti"\nA = [[1.0]]\nB = [[1.0]]\nD = [[1.0]]\n'
     '[controller]\nrate_hz = 0.001\n', ("plant.toml:3:", "plant.A, B", "rate_hz = 0.001")),
    ("arm-inertia-overflow", '[plant]\nkind = "two_link_arm"\nm1 = 1e300\nm2 = 1e300\nl1 = 1e10\n'
     '[controller]\nrate_hz = 100.0\n', ("plant.l1, l2, m1, m2", "M(q0)")),
]


@pytest.mark.parametrize("name,text,parts", DERIVED, ids=[c[0] for c in DERIVED])
def test_derived_quantities_refused_at_configuration_time(tmp_path, name, text, parts):
    write(tmp_path / "p.lqt", p_tables(ramp(20, 0.5), 8.0))
    plant_file(tmp_path / "plant.toml", text)
    refused(controller("--tables", "p.lqt", "--plant", "plant.toml", "--log", "log.csv",
                       cwd=tmp_path), *parts, prefix="lqtrack-controller: plant.toml:")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.lqt", "plant.toml"]


@pytest.mark.parametrize("hw,parts", [
    ("dac_limit = 1e308\ndac_bits = 12",
     ("hardware.dac_limit = 1e+308", "hardware.dac_bits = 12")),
    ("quantization = 1e-310", ("hardware.quantization = 1e-310", "denormal")),
    ("noise_std = 5e-324", ("hardware.noise_std = 5e-324", "denormal")),
])
def test_job_hardware_derived_quantities_refused(tmp_path, hw, parts):
    (tmp_path / "job.toml").write_text(JOB.replace("dac_limit = 10.0\ndac_bits = 12", hw))
    refused(cli("generate", "job.toml", "-o", "out", cwd=tmp_path), "job.toml", *parts,
            prefix="lqtrack")
    assert not (tmp_path / "out").exists()


def test_sub_rate_has_one_range_in_the_job_and_the_runtime(tmp_path):
    """plant.sub_rate in [1000, 1e6] Hz, from the schema on both sides."""
    arm = ('[plant]\nkind = "two_link_arm"\nsub_rate = 2e6\n[controller]\nrate_hz = 100.0\n')
    tables = write(tmp_path / "p.lqt", p_tables(ramp(20, 0.5), 8.0))
    plant = plant_file(tmp_path / "plant.toml", arm)
    refused(controller("--check", tables, "--plant", plant),
            "plant.sub_rate = 2e6, expected a number in [1000, 1e6] Hz",
            prefix="lqtrack-controller:")
    job = (Path(__file__).parents[1] / "examples" / "arm.toml").read_text()
    (tmp_path / "arm.toml").write_text(job.replace("sub_rate = 1000.0", "sub_rate = 2e6", 1))
    refused(cli("generate", "arm.toml", "-o", "out", cwd=tmp_path), "hardware.sub_rate",
            "<= 1e+06", prefix="lqtrack")


# ---- 11 B: tables match their plant --------------------------------------------------------

@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    """A job generated and run once by the real CLI: its tables and the PLANT.toml it wrote."""
    d = tmp_path_factory.mktemp("job")
    (d / "job.toml").write_text(JOB)
    proc = cli("run", "job.toml", "-o", "out", cwd=d)
    assert proc.returncode == 0, proc.stderr
    return d / "out" / "j-p.lqt", d / "out" / "j-p.plant.toml"


def test_generated_tables_run_on_their_own_plant(generated, tmp_path):
    tables, plant = generated
    proc = controller("--tables", tables, "--plant", plant, "--log", tmp_path / "l.csv")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "l.csv").read_text().startswith("tick,t,")  # no model lines: they match


def test_edited_plant_refused_with_both_files_and_the_field(generated, tmp_path):
    tables, plant = generated
    edited = plant_file(tmp_path / "edited.toml",
                        plant.read_text().replace("omega_h = 80.0", "omega_h = 60.0"))
    log = tmp_path / "l.csv"
    line = refused(controller("--tables", tables, "--plant", edited, "--log", log),
                   str(tables), str(edited), "omega_h = 80", "omega_h = 60",
                   "regenerate the tables for this plant, or set [plant] model_mismatch = true",
                   prefix="lqtrack-controller:")
    assert not log.exists()
    # --check says the same
    assert refused(controller("--check", tables, "--plant", edited),
                   prefix="lqtrack-controller:") == line
    # a changed delay is a different model too (the tables were computed without it)
    delayed = plant_file(tmp_path / "delayed.toml",
                         plant.read_text().replace("delay = false", "delay = true"))
    refused(controller("--check", tables, "--plant", delayed), "delay = 0", "delay = 1",
            prefix="lqtrack-controller:")


def test_model_mismatch_true_runs_and_the_log_records_both_models(generated, tmp_path):
    tables, plant = generated
    text = plant.read_text().replace("omega_h = 80.0", "omega_h = 60.0")
    text = text.replace('kind = "hydraulic"', 'kind = "hydraulic"\nmodel_mismatch = true')
    edited = plant_file(tmp_path / "mismatch.toml", text)
    log = tmp_path / "l.csv"
    proc = controller("--tables", tables, "--plant", edited, "--log", log)
    assert proc.returncode == 0, proc.stderr
    head = log.read_text().splitlines()[:4]
    assert head[0].startswith("# model_mismatch = true")
    assert head[1].startswith("# tables plant_model: kind=hydraulic;") and "omega_h=80;" in head[1]
    assert head[2].startswith("# plant plant_model: kind=hydraulic;") and "omega_h=60;" in head[2]
    assert head[3].startswith("tick,t,")
    # the log reader takes the preamble as such: the rows are the controller's ticks
    from lqtrack.run.runner import read_log

    run = read_log(log)
    assert run.preamble[0].startswith("model_mismatch = true") and len(run.preamble) == 3
    assert run["tick"][0] == 0 and np.all(np.diff(run["tick"]) == 1)


def test_tables_without_a_plant_model_are_accepted_unchecked(tmp_path):
    """Format 1.0 tables (no plant_model section) run on any plant that fits their shape."""
    tables = write(tmp_path / "p.lqt", p_tables(ramp(20, 0.5), 8.0))
    for omega in (30.0, 62.8):
        plant = plant_file(tmp_path / "plant.toml", hydraulic_toml(omega_h=omega))
        proc = controller("--tables", tables, "--plant", plant, "--log", tmp_path / "l.csv")
        assert proc.returncode == 0, proc.stderr


def test_python_and_cpp_build_the_same_model_text(generated):
    """The text recorded by generate (Python) equals the one the runtime builds from the
    PLANT.toml that run wrote (C++), byte for byte."""
    from lqtrack import _runtime
    from lqtrack.tables import read_tables

    tables, plant = generated
    text = read_tables(tables).plant_model
    assert text == ("kind=hydraulic;axes=1;states=3;T=0.01;delay=0;"
                    f"K={0.8:.17g};omega_h=80;zeta={0.3:.17g}")
    assert _runtime.plant_model_text(plant.read_text()) == text


# ---- TOML: inline tables and dotted keys are read as Python's tomllib reads them ----------

def test_inline_tables_and_dotted_keys_run_as_the_header_form(tmp_path):
    tables = write(tmp_path / "p.lqt", p_tables(ramp(30, 0.5), 8.0))
    headers = plant_file(tmp_path / "h.toml", hydraulic_toml(
        omega_h=70.0, card='dac_min = -10.0\ndac_max = 10.0\ndac_bits = 12\n'
        '[[card.fault]]\nkind = "offset"\ntick = 5\nvalue = 0.01\n'))
    inline = plant_file(tmp_path / "i.toml",
                        'plant = {kind = "hydraulic", axes = 1, omega_h = 70.0, zeta = 0.3, '
                        'K = 1.0}\ncontroller.rate_hz = 100.0\n'
                        'card = { dac_min = -10.0, dac_max = 10.0, dac_bits = 12, '
                        'fault = [{kind = "offset", tick = 5, value = 0.01}] }\n')
    import tomllib
    assert tomllib.loads(inline.read_text())["card"]["fault"][0]["tick"] == 5
    for p in (headers, inline):
        proc = controller("--tables", tables, "--plant", p, "--log", tmp_path / f"{p.stem}.csv")
        assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "h.csv").read_bytes() == (tmp_path / "i.csv").read_bytes()


@pytest.mark.parametrize("text,part", [
    ('plant = {kind = "hydraulic",}\n', "plant.toml:1: trailing comma in an inline table"),
    ('plant = {kind = "hydraulic"\n}\n', "plant.toml:1: an inline table must be on one line"),
    ('plant.kind = "hydraulic"\n[plant]\n', "plant.toml:2: table [plant] defined twice"),
    ('plant = {kind = "hydraulic"}\n[plant.x]\n',
     "plant.toml:2: [plant.x] but plant is an inline table"),
    ('[plant]\nkind = "hydraulic"\nK = 1\nK.x = 2\n',
     "plant.toml:4: key K: K is already defined as integer"),
    ('"plant" = 1\n', "plant.toml:1: quoted keys are not supported"),
])
def test_toml_subset_refusals_name_the_line(tmp_path, text, part):
    tables = write(tmp_path / "p.lqt", p_tables(ramp(20, 0.5), 8.0))
    plant = plant_file(tmp_path / "plant.toml", text)
    refused(controller("--check", tables, "--plant", plant), part, prefix="lqtrack-controller:")


def test_utf8_bom_accepted(tmp_path):
    tables = write(tmp_path / "p.lqt", p_tables(ramp(20, 0.5), 8.0))
    plant = tmp_path / "plant.toml"
    plant.write_bytes(b"\xef\xbb\xbf" + hydraulic_toml().encode())
    assert controller("--check", tables, "--plant", plant).returncode == 0



@pytest.mark.parametrize("text,wanted", [
    ('[plant]\nkind = "hydraulic"\nomgea_h = 80.0\n',
     "unknown key plant.omgea_h (did you mean omega_h?"),
    ('[plnt]\nkind = "hydraulic"\n', "unknown key plnt (did you mean plant?"),
    ('[plant]\nkind = "hydraulic"\n[card]\nnoise_sd = 1e-4\n',
     "unknown key card.noise_sd (did you mean noise_std?"),
])
def test_unknown_plant_key_suggests_the_nearest(tmp_path, text, wanted):
    plant = tmp_path / "plant.toml"
    plant.write_text(text)
    table = write(tmp_path / "p.lqt", p_tables(ramp(20, 0.5), 8.0))
    proc = controller("--tables", table, "--plant", plant, "--log", tmp_path / "l.csv")
    refused(proc, wanted, prefix="lqtrack-controller:")
    assert not (tmp_path / "l.csv").exists()


def test_a_far_key_gets_no_suggestion(tmp_path):
    plant = tmp_path / "plant.toml"
    plant.write_text('[plant]\nkind = "hydraulic"\nbanana_split = 1\n')
    table = write(tmp_path / "p.lqt", p_tables(ramp(20, 0.5), 8.0))
    proc = controller("--tables", table, "--plant", plant, "--log", tmp_path / "l.csv")
    msg = refused(proc, "unknown key plant.banana_split (expected one of:",
                  prefix="lqtrack-controller:")
    assert "did you mean" not in msg

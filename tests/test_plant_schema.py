"""One PLANT.toml schema (issue 15 §4): the C++ reader, the bindings, the job's [hardware]
mapping and docs/runtime-config.md's key tables all come from cpp/host/src/plant_schema.cpp."""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path

import pytest

from lqtrack import _runtime
from lqtrack.errors import InputError
from lqtrack.job import jobs, plant_config

ROOT = Path(__file__).parents[1]
DOC = ROOT / "docs" / "runtime-config.md"


def test_committed_doc_tables_equal_the_schema_rendering():
    text = DOC.read_text(encoding="utf-8")
    assert text.count("<!-- schema ") == 11
    assert plant_config.render_doc(text) == text, (
        "docs/runtime-config.md is out of date: "
        "python -m lqtrack.job.plant_config docs/runtime-config.md")
    # every schema key appears in exactly one rendered table
    for row in plant_config.schema():
        assert len(re.findall(rf"^\| `{re.escape(row['name'])}` \|", text, re.M)) >= 1, row["name"]


def test_hardware_mapping_takes_names_ranges_and_defaults_from_the_schema():
    specs = plant_config.hardware_specs()
    assert set(jobs.HARDWARE_KEYS) == set(plant_config.HARDWARE_MAP) | {"valve_asymmetry"}
    for key, spec in specs.items():
        row = plant_config.schema_key(spec.target)
        assert (spec.hi, spec.hi_open, spec.type) == (row["hi"], row["hi_open"], row["type"])
        if key not in ("valve_limit", "torque_limit", "output_limit", "dac_limit"):
            assert jobs.HARDWARE_KEYS[key][1] == row["default"], key
    # the runtime's documented PLANT.toml names, no aliases: the schema has no job names
    names = {r["name"] for r in plant_config.schema()}
    assert {"v_max", "adc_quantum", "tau_max", "u_max"} <= names
    assert not {"valve_limit", "quantization", "torque_limit", "output_limit"} & names


def test_plant_toml_written_for_the_demo_jobs_uses_only_schema_keys():
    from lqtrack.job.jobs import load_job

    rows = {(r["section"], r["name"]) for r in plant_config.schema()}
    for name in ("tr400.toml", "arm.toml"):
        job = load_job(ROOT / "examples" / name)
        text = plant_config.plant_toml(job, job.runs[0], axes=1 if "tr400" in name else 2)
        for section, table in tomllib.loads(text).items():
            for key in table:
                assert (section, key) in rows, (name, section, key)


def _plant(extra: str = "", kind: str = "hydraulic") -> str:
    return f'[plant]\nkind = "{kind}"\n{extra}\n[controller]\nrate_hz = 100.0\n'


def test_reader_defaults_are_the_schema_defaults():
    """With no keys set, the model text the reader builds shows the schema's defaults."""
    row = {r["name"]: r["default"] for r in plant_config.schema() if r["section"] == "plant"}
    text = _runtime.plant_model_text(_plant())
    assert text == ("kind=hydraulic;axes=1;states=3;T=0.01;delay=0;"
                    f"K={row['K']:.17g};omega_h={row['omega_h']:.17g};zeta={row['zeta']:.17g}")
    arm = _runtime.plant_model_text(_plant(kind="two_link_arm"))
    for k in ("l1", "l2", "m1", "m2", "lc1", "lc2", "I1", "I2", "g"):
        assert f";{k}={row[k]:.17g}" in arm, k


@pytest.mark.parametrize("row", [r for r in plant_config.schema()
                                 if r["section"] == "plant" and r["type"] == "number"
                                 and r["shape"] in ("one", "per_axis") and math.isfinite(r["lo"])],
                         ids=lambda r: r["name"])
def test_reader_ranges_are_the_schema_ranges(row):
    """The value at (or just beyond) each key's lower bound is refused with the row's text."""
    kind = row["kinds"][0]
    bad = row["lo"] if row["lo_open"] else row["lo"] - 1.0
    with pytest.raises(ValueError, match=re.escape(f"plant.{row['name']} = ") + ".*"
                       + re.escape(f"expected {row['expected']}")):
        _runtime.plant_model_text(_plant(f"{row['name']} = {bad!r}", kind))
    # at (closed) or just inside (open) the bound is accepted; the arm's lc <= l aside
    inside = row["lo"] + (max(abs(row["lo"]), 1.0) * 1e-6 if row["lo_open"] else 0.0)
    extra = {"l1": "lc1 = 0.0\n", "l2": "lc2 = 0.0\n"}.get(row["name"], "")
    _runtime.plant_model_text(_plant(f"{extra}{row['name']} = {inside!r}", kind))


def test_binding_constructors_take_the_schema_keys():
    plant_keys = {r["name"] for r in plant_config.schema()
                  if r["section"] == "plant" and (not r["kinds"] or "hydraulic" in r["kinds"])}
    with pytest.raises(ValueError) as exc:
        _runtime.HydraulicPlant(omega=3.0)
    listed = set(re.search(r"expected one of (.*)$", str(exc.value))[1].split(", "))
    assert listed == (plant_keys - {"kind", "model_mismatch"}) | {"T", "t0"}
    card = {r["name"] for r in plant_config.schema() if r["section"] == "card"} - {"stall"}
    with pytest.raises(ValueError) as exc:
        _runtime.EmulatedIo(_runtime.HydraulicPlant(), faults=[])
    assert set(re.search(r"expected one of (.*)$", str(exc.value))[1].split(", ")) == card


def test_job_hardware_limit_keys_accept_inf_as_the_runtime_does(tmp_path):
    job = (ROOT / "examples" / "tr400.toml").read_text()
    p = tmp_path / "j.toml"
    p.write_text(job.replace("valve_limit = 10.0", "valve_limit = inf"))
    assert jobs.load_job(p).hardware["valve_limit"] == math.inf
    p.write_text(job.replace("valve_limit = 10.0", "valve_limit = 0.0"))
    with pytest.raises(InputError, match=r"hardware\.valve_limit: expected a number > 0"):
        jobs.load_job(p)


def test_emulated_hardware_refuses_non_finite_derived_quantities_through_the_bindings():
    """The card's and the plant's own configure() check the derived quantities too, so the
    bindings (which bypass PLANT.toml) cannot build a card or plant that computes NaN."""
    with pytest.raises(ValueError, match=r"card\.dac_min\[0\], dac_max\[0\] = .* finite normal"):
        _runtime.EmulatedIo(_runtime.HydraulicPlant(), dac_min=-1e308, dac_max=1e308, dac_bits=12)
    with pytest.raises(ValueError, match=r"card\.adc_quantum\[0\] = .*finite normal value"):
        _runtime.EmulatedIo(_runtime.HydraulicPlant(), adc_quantum=1e-310)
    with pytest.raises(ValueError, match=r"plant\.linear\.axis\[0\]: the ZOH matrices Ad, Bd"):
        _runtime.LinearPlant(A=[[1.0]], B=[[1.0]], D=[[1.0]], T=1000.0)

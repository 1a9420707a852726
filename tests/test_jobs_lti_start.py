"""Job/API parity: `kind = "lti"` plants in jobs (the API's checks, errors naming the key) and
where a linear plant starts (`start`, `x0`), checked through the compiled runtime's log."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from lqtrack.errors import InputError
from lqtrack.job.jobs import load_job
from lqtrack.run.pipeline import build_reference, run, tables_for
from lqtrack.run.runner import read_log

LTI = """
[job]
name = "lti"
[plant]
kind = "lti"
A = [[0.0, 1.0], [0.0, 0.0]]
B = [[0.0], [1.0]]
D = [[1.0, 0.0]]
{extra}
[reference]
kind = "polyline"
waypoints = [[0.02], [0.12], [0.05]]
speed = 0.1
t_start = 0.3
dwell = 0.2
t_end = 3.0
[[run]]
name = "lq"
law = "lq"
Q = 1e4
P = 1.0
method = "{method}"
horizon = "infinite"
"""


def _job(tmp_path: Path, extra: str = "", method: str = "discrete", text: str = LTI):
    tmp_path.mkdir(parents=True, exist_ok=True)
    p = tmp_path / "job.toml"
    p.write_text(text.replace("{extra}", extra).replace("{method}", method))
    return load_job(p)


def test_lti_job_gain_is_the_papers_double_integrator_gain(tmp_path):
    """§4: the double integrator (3)-(4) with q = 1e4, p = 1 has G = [-100, -sqrt(200)]."""
    job = _job(tmp_path, method="continuous")
    t = tables_for(job, job.runs[0], build_reference(job))
    assert t.law == "lq_continuous" and t.G.shape == (1, 1, 1, 2)
    np.testing.assert_allclose(t.G[0, 0, 0], [-100.0, -math.sqrt(200.0)], rtol=1e-9)
    assert t.plant_model.startswith("kind=lti;axes=1;states=2;T=0.01;delay=0;A=0,1,0,0;B=0,1;")


@pytest.mark.parametrize("edit,key,words", [
    ("A = [[0.0, 1.0], [0.0, 0.0]]", "plant.A", ("square",)),
    ("B = [[0.0], [1.0]]", "plant.B", ("rows like A",)),
    ("D = [[1.0, 0.0]]", "plant.D", ("columns like A",)),
])
def test_lti_shapes_refused_naming_the_matrix(tmp_path, edit, key, words):
    bad = {"A = [[0.0, 1.0], [0.0, 0.0]]": "A = [[0.0, 1.0]]",
           "B = [[0.0], [1.0]]": "B = [[0.0], [1.0], [2.0]]",
           "D = [[1.0, 0.0]]": "D = [[1.0, 0.0, 0.0]]"}[edit]
    with pytest.raises(InputError) as exc:
        _job(tmp_path, text=LTI.replace(edit, bad))
    msg = str(exc.value)
    assert f"job.toml: {key}:" in msg and all(w in msg for w in words), msg


@pytest.mark.parametrize("edit,bad,key,words", [
    ("A = [[0.0, 1.0], [0.0, 0.0]]", "A = 3", "plant.A", ("a matrix",)),
    ("A = [[0.0, 1.0], [0.0, 0.0]]", "A = [[0.0, 1.0], [0.0]]", "plant.A", ("same length",)),
    ("A = [[0.0, 1.0], [0.0, 0.0]]", 'A = [[0.0, "x"], [0.0, 0.0]]', "plant.A", ("row 0",)),
    ("B = [[0.0], [1.0]]", "B = [[0.0, 1.0], [1.0, 0.0]]", "plant.B", ("expected 1",)),
    ("D = [[1.0, 0.0]]", "D = [[1.0, 0.0], [0.0, 1.0]]", "plant.D", ("expected 1",)),
    ('law = "lq"', 'law = "p"\nKp = 2.0', "run[0].law", ("needs plant.kind",)),
    ("[reference]", "x0 = [0.0, 0.0]\nstart = \"origin\"\n[reference]", "plant.x0",
     ("not both",)),
    ("[reference]", "x0 = [0.0, 0.0, 1.0]\n[reference]", "plant.x0", ("expected 2 numbers",)),
    ("[reference]", 'start = "at_rest"\n[reference]', "plant.start", ("on_reference",)),
])
def test_lti_and_start_errors_name_the_key(tmp_path, edit, bad, key, words):
    with pytest.raises(InputError) as exc:
        _job(tmp_path, text=LTI.replace(edit, bad, 1))
    msg = str(exc.value)
    assert f"job.toml: {key}:" in msg and all(w in msg for w in words), msg


def _run(tmp_path: Path, extra: str) -> dict[str, np.ndarray]:
    job = _job(tmp_path, extra)
    logs = run(job, tmp_path / "out")
    return read_log(logs["lq"])


def test_lti_job_runs_where_it_was_predicted(tmp_path):
    """The ZOH prediction of the discrete law is what the emulated lti plant does; the plant
    starts at rest on the path's first point, 20 mm off the origin (no false start error)."""
    job = _job(tmp_path)
    t = tables_for(job, job.runs[0], build_reference(job))
    log = _run(tmp_path, "")
    assert log["ytrue0"][0] == 0.02
    n = min(len(log["t"]), t.N)
    np.testing.assert_allclose(log["ytrue0"][:n], t.y_opt[:n, 0, 0], rtol=0, atol=1e-9)
    # not the 20 mm start; up to 0.2 s before the end (S = 0 lets go at t_f, (18))
    before = log["t"][:n] < 2.8
    assert np.abs(log["r0"][:n] - log["ytrue0"][:n])[before].max() < 5e-3  # corners: 3.6 mm


def test_start_origin_and_x0(tmp_path):
    origin = _run(tmp_path / "a", 'start = "origin"')
    assert origin["ytrue0"][0] == 0.0
    assert origin["r0"][0] - origin["ytrue0"][0] == 0.02  # the 20 mm the path starts off 0
    given = _run(tmp_path / "b", "x0 = [0.01, 0.0]")
    assert given["ytrue0"][0] == 0.01
    plant = (tmp_path / "b" / "out" / "lti-lq.plant.toml").read_text()
    assert "x0 = [[0.01, 0.0]]" in plant and 'kind = "lti"' in plant


def test_hydraulic_starts_on_the_reference_by_default(tmp_path):
    """A sawtooth with an offset: the joint starts at rest at the offset, z = (r0, 0, 0)."""
    text = """
[job]
name = "h"
[plant]
kind = "hydraulic"
omega_h = 60.0
zeta = 0.3
K = 1.0
[servo]
bandwidth = 18.5
[reference]
kind = "sawtooth"
amplitude = 0.1
velocity = 0.5
periods = 1
offset = 0.3
t_start = 0.2
[[run]]
name = "p"
law = "p"
"""
    job = _job(tmp_path, text=text)
    logs = run(job, tmp_path / "out")
    log = read_log(logs["p"])
    assert log["ytrue0"][0] == 0.3 and log["u0"][0] == 0.0  # at rest on r0: no start kick
    plant = (tmp_path / "out" / "h-p.plant.toml").read_text()
    assert "x0 = [[0.3, 0.0, 0.0]]" in plant

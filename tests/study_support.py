"""The TR400 joint of examples/tr400.toml as a job text for the mismatch, sweep and
identification tests: noise sigma = 1e-4 rad, 16-bit encoder, a 12-bit D/A, and an optional
[truth] (the machine)."""

from __future__ import annotations

from pathlib import Path

from lqtrack.job.jobs import Job, load_job


def tr400_text(name: str = "tr400m", truth: str = "", *, periods: int = 2,
               plant: str = "omega_h = 80.0\nzeta = 0.3\nK = 0.4\n") -> str:
    return f"""\
[job]
name = "{name}"
T = 0.01
unit = "rad"

[plant]
kind = "hydraulic"
{plant}
[servo]
bandwidth = 18.5

[hardware]
valve_limit = 10.0
dac_limit = 10.0
dac_bits = 12
quantization = 9.587379924285257e-05
noise_std = 1e-4
seed = 1

[reference]
kind = "sawtooth"
amplitude = 0.5
velocity = 0.5
periods = {periods}
t_start = 1.0
t_end = {2.0 + 4.0 * periods}

[[run]]
name = "p"
law = "p"

[[run]]
name = "lq_simplified"
law = "lq_simplified"
method = "discrete"

[[run]]
name = "lq_full"
law = "lq_full"
method = "discrete"
{"[truth]" + chr(10) + truth if truth else ""}"""


def tr400_job(tmp: Path, name: str = "tr400m", truth: str = "", **kw: object) -> Job:
    path = tmp / f"{name}.toml"
    path.write_text(tr400_text(name, truth, **kw), encoding="utf-8")  # type: ignore[arg-type]
    return load_job(path)

"""Excitation for identifying a hydraulic joint under its P servo: a position reference (PRBS or
chirp) that stays inside the joint's stroke and asks the valve for at most a fraction of its
limit, as one would run it on the machine. Only the job's [plant] (the user's model), [servo]
and [hardware] are used, never its [truth]."""

from __future__ import annotations

import math

import numpy as np

from lqtrack.errors import InputError
from lqtrack.job.jobs import Job, RunSpec, servo_gain
from lqtrack.model import references


def stroke(job: Job) -> tuple[float, float]:
    """The joint's range: that of the job's own reference (the motion it is there to make)."""
    from lqtrack.run.pipeline import build_reference

    r = np.asarray(build_reference(job).r, float)[:, 0]
    lo, hi = float(r.min()), float(r.max())
    if not hi > lo:
        raise InputError(f"{job.path}: [reference] does not move: no stroke to excite within")
    return lo, hi


def amplitude(job: Job, run: RunSpec, *, valve_fraction: float = 0.5) -> float:
    """Half the largest reference step: a step of 2 a asks Kp 2 a of the valve, at most
    valve_fraction of its limit (of the D/A range or the output limit if smaller), and 2 a fits
    in a quarter of the stroke."""
    hw = job.run_hardware(run)
    limits = [x for x in (hw["valve_limit"], hw["dac_limit"], hw["output_limit"])
              if x is not None and math.isfinite(x)]
    lo, hi = stroke(job)
    a = (hi - lo) / 8.0
    if limits:
        a = min(a, valve_fraction * min(limits) / (2.0 * servo_gain(job, run)))
    return a


def prbs(job: Job, run: RunSpec, seconds: float, *, seed: int, hold: int = 4,
         valve_fraction: float = 0.5) -> references.Reference:
    """A pseudo-random binary position reference ±a about the middle of the stroke, switching
    at most every `hold` ticks (a random whole number of holds), starting and ending at rest at
    0 through ramps of 0.5 s, so the servo starts from where the joint is."""
    T = job.T
    lo, hi = stroke(job)
    a = amplitude(job, run, valve_fraction=valve_fraction)
    mid = min(max(0.5 * (lo + hi), lo + a), hi - a)
    rng = np.random.default_rng(seed)
    n = round(seconds / T)
    levels = np.empty(n)
    k = 0
    while k < n:
        run_len = hold * int(rng.integers(1, 6))
        levels[k:k + run_len] = mid + a * (1.0 if rng.random() < 0.5 else -1.0)
        k += run_len
    ramp = round(0.5 / T)
    w = np.ones(n)
    w[:ramp] = np.linspace(0.0, 1.0, ramp)  # into the excitation from 0, out of it to 0
    w[-ramp:] = np.linspace(1.0, 0.0, ramp)
    r = np.concatenate([np.zeros(ramp), w * levels, np.zeros(ramp)])
    return references.samples(r, T)


def chirp(job: Job, run: RunSpec, seconds: float, *, f0: float = 0.2, f1: float | None = None,
          valve_fraction: float = 0.5) -> references.Reference:
    """A logarithmic chirp a sin(phi(t)) from f0 to f1 Hz (default: 0.4 of Nyquist), its
    amplitude cut where Kp a 2 pi f / (K Kp) would pass the valve fraction, inside the stroke."""
    T = job.T
    f1 = 0.4 / (2.0 * T) if f1 is None else f1
    a = amplitude(job, run, valve_fraction=valve_fraction)
    n = round(seconds / T)
    t = np.arange(n) * T
    k = math.log(f1 / f0) / seconds
    phase = 2.0 * math.pi * f0 * (np.exp(k * t) - 1.0) / k
    f = f0 * np.exp(k * t)
    bw = job.plant["K"] * servo_gain(job, run)
    amp = a * np.minimum(1.0, bw / (2.0 * math.pi * f))  # past the servo bandwidth: velocity-bound
    r = amp * np.sin(phase)
    return references.samples(np.concatenate([r, np.zeros(round(0.5 / T))]), T)

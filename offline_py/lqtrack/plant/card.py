"""The I/O card of a PLANT.toml for a plant process written in Python: the file is checked by
the runtime's own reader (``_runtime.plant_model_text``, the messages of lqtrack-plant), then
its [card] is applied as the emulated card applies it (docs/runtime-config.md, [card]): per
input value + noise, clamped to [adc_min, adc_max], rounded to adc_quantum; per output clamped
to [dac_min, dac_max], rounded to one of 2^dac_bits codes, held until the next write."""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lqtrack import _runtime
from lqtrack.errors import InputError

# [card] keys the emulated card has and a Python plant does not: refused, not ignored.
_NOT_EMULATED = ("fault", "stall")


def _schema_default(section: str, name: str) -> Any:
    for row in _runtime.plant_schema():
        if row["section"] == section and row["name"] == name:
            return row["default"]
    raise KeyError(f"{section}.{name}")


def _per_channel(table: dict, section: str, name: str, n: int) -> np.ndarray:
    v = table.get(name, _schema_default(section, name))
    v = np.broadcast_to(np.asarray(v, float), (n,)) if np.ndim(v) == 0 else np.asarray(v, float)
    return np.array(v, float)


@dataclass
class PlantFile:
    """What a Python plant process takes from PLANT.toml."""

    path: Path
    kind: str
    inputs: int                # A/D channels: q then q' per joint
    outputs: int               # D/A channels: one torque per joint
    q0: np.ndarray
    qd0: np.ndarray
    truth: int                 # true outputs: the frame's x, y (two_link_arm); x, y, z, q (urdf)
    tau_max: np.ndarray
    rate_hz: float
    dropout_limit: int
    card: Card


def read_plant_file(path: str | Path) -> PlantFile:
    """PLANT.toml, checked by the runtime's reader; InputError with its one-line message."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"{p}: cannot read PLANT.toml: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise InputError(f"{p}: PLANT.toml is not UTF-8 text") from None
    try:
        _runtime.plant_model_text(text, str(p))
    except ValueError as exc:
        raise InputError(str(exc).splitlines()[0] if str(exc) else f"{p}: refused") from None
    doc = tomllib.loads(text)
    plant, card = doc["plant"], doc.get("card", {})
    controller, faults = doc["controller"], doc.get("faults", {})
    if plant["kind"] not in ("two_link_arm", "urdf"):
        raise InputError(f"{p}: plant.kind = {plant['kind']!r}: the MuJoCo plant serves the "
                         "arms (kind \"two_link_arm\" or \"urdf\")")
    for key in _NOT_EMULATED:
        if key in card:
            raise InputError(f"{p}: card.{key}: not emulated by the MuJoCo plant (use "
                             "lqtrack-plant for injected faults, stalls and disturbances)")
    if np.any(np.asarray(card.get("disturbance_std", 0.0), float) != 0.0):
        raise InputError(f"{p}: card.disturbance_std: not emulated by the MuJoCo plant (use "
                         "lqtrack-plant for injected faults, stalls and disturbances)")
    rate = float(controller["rate_hz"])
    if "rate_hz" in card and not math.isclose(float(card["rate_hz"]), rate, rel_tol=1e-12):
        raise InputError(f"{p}: card.rate_hz above controller.rate_hz: the I/O link carries one "
                         "sample per control tick (docs/io-protocol.md)")
    # a URDF arm's joint count is its exported model's nv (docs/arms.md), checked by the reader
    urdf = plant["kind"] == "urdf"
    joints = int(plant["model"][1]) if urdf else 2
    nin, nout = 2 * joints, joints
    return PlantFile(
        path=p, kind=plant["kind"], inputs=nin, outputs=nout,
        q0=_per_channel(plant, "plant", "q0", joints),
        qd0=_per_channel(plant, "plant", "qd0", joints),
        truth=3 + joints if urdf else 2,
        tau_max=_per_channel(plant, "plant", "tau_max", joints),
        rate_hz=rate,
        dropout_limit=int(faults.get("dropout_limit", _schema_default("faults", "dropout_limit"))),
        card=Card(card, nin, nout))


class Card:
    """The [card] of PLANT.toml on a plant's sensor and actuator values."""

    def __init__(self, card: dict, nin: int, nout: int):
        self.quantum = _per_channel(card, "card", "adc_quantum", nin)
        self.noise_std = _per_channel(card, "card", "noise_std", nin)
        self.adc_min = _per_channel(card, "card", "adc_min", nin)
        self.adc_max = _per_channel(card, "card", "adc_max", nin)
        self.dac_min = _per_channel(card, "card", "dac_min", nout)
        self.dac_max = _per_channel(card, "card", "dac_max", nout)
        self.dac_bits = _per_channel(card, "card", "dac_bits", nout).astype(int)
        self.seed = int(card.get("seed", _schema_default("card", "seed")))
        self.codes = np.where(self.dac_bits > 0, np.ldexp(1.0, self.dac_bits), 0.0)
        with np.errstate(invalid="ignore"):
            self.lsb = np.where(self.dac_bits > 0, (self.dac_max - self.dac_min)
                                / np.where(self.codes > 0, self.codes, 1.0), 0.0)
        self.noisy = np.flatnonzero(self.noise_std > 0.0)
        # an ideal converter (no range, resolution or noise) passes its values through
        self.ideal_dac = bool(np.all(self.dac_bits == 0) and np.all(np.isinf(self.dac_min))
                              and np.all(np.isinf(self.dac_max)))
        self.ideal_adc = bool(self.noisy.size == 0 and np.all(self.quantum == 0.0)
                              and np.all(np.isinf(self.adc_min)) and np.all(np.isinf(self.adc_max)))
        self.reset()

    def reset(self) -> None:
        """The start of a session: the noise stream from its seed, the D/A at zero output."""
        self.rng = _runtime.Rng(self.seed)
        self.dac = self.convert_output(np.zeros(len(self.dac_min)))

    def convert_output(self, u: np.ndarray) -> np.ndarray:
        if self.ideal_dac:
            return np.array(u, float)
        v = np.clip(u, self.dac_min, self.dac_max)
        code = np.clip(np.round((v - self.dac_min) / np.where(self.lsb > 0, self.lsb, 1.0)),
                       0.0, self.codes - 1.0)
        return np.where(self.dac_bits > 0, self.dac_min + code * self.lsb, v)

    def write(self, u: np.ndarray) -> None:
        self.dac = self.convert_output(np.asarray(u, float))

    def sample(self, raw: np.ndarray) -> np.ndarray:
        """One A/D conversion of the plant's sensor values."""
        y = np.array(raw, float)
        if self.ideal_adc:
            return y
        for i in self.noisy:  # one draw per noisy channel per sample, in channel order
            y[i] += self.noise_std[i] * self.rng.normal()
        y = np.clip(y, self.adc_min, self.adc_max)
        q = np.where(self.quantum > 0, self.quantum, 1.0)
        return np.where(self.quantum > 0, q * np.round(y / q), y)

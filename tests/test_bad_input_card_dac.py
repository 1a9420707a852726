"""The emulated card's D/A range must give a finite code step (issue 11 A, the card side): an
overflowing range is refused before the run (exit 2, one line naming the keys, no log) instead
of writing NaN to the plant and faulting at tick 1 as a "sensor fault ... -nan"."""

from __future__ import annotations

import pytest

from lqtrack.errors import EXIT_BAD_INPUT, RuntimeFault
from lqtrack.run.runner import run_controller
from runtime_support import hydraulic_toml, p_tables, plant_file, ramp, write


@pytest.mark.parametrize("lo, hi, bits, step", [
    ("-1e308", "1e308", 12, "inf"),    # (max - min) overflows
    ("-1e308", "1e308", 1, "inf"),
    ("-1e-310", "1e-310", 24, "1.19"),  # a denormal step: no usable codes
])
def test_overflowing_dac_range_is_refused(tmp_path, lo, hi, bits, step):
    tables = write(tmp_path / "p.lqt", p_tables(ramp(50, 0.5), 10.0))
    plant = plant_file(tmp_path / "plant.toml", hydraulic_toml(
        card=f"dac_min = {lo}\ndac_max = {hi}\ndac_bits = {bits}\n"))
    log = tmp_path / "log.csv"
    with pytest.raises(RuntimeFault) as info:
        run_controller(tables, plant, log)
    msg = str(info.value)
    assert info.value.returncode == EXIT_BAD_INPUT
    assert "\n" not in msg and "Traceback" not in msg
    keys = f"card.dac_min[0], dac_max[0] = {float(lo):.15g}, {float(hi):.15g}"  # C's %.15g
    assert f"{keys} with dac_bits[0] = {bits}" in msg
    assert f"= {step}" in msg and "expected a finite normal number" in msg
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.lqt", "plant.toml"]  # no log

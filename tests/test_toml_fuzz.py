"""Fuzzing the C++ PLANT.toml reader (TOML parser and configuration reader) under
AddressSanitizer and UndefinedBehaviorSanitizer: 1e5 deterministic text mutations of valid
PLANT.toml files (cpp/fuzz/toml_standalone_driver.cpp) find nothing."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

from conftest import SANITIZER_ENV
from tables_testlib import status_codes

RUNS = 100_000

SEEDS = {
    "hydraulic.toml": """[plant]
kind = "hydraulic"
axes = 2
omega_h = [62.8, 70.0]
zeta = 0.3
K = 1.0
v_max = 10.0
x0 = [0.1, 0, 0]
[card]
adc_quantum = 1e-5
noise_std = 1e-4
dac_min = -10.0
dac_max = 10.0
dac_bits = 12
seed = 7
[[card.fault]]
kind = "nan"
tick = 3
channel = 0
[[card.stall]]
tick = 2
seconds = 0.5
[controller]
rate_hz = 100.0
delay = true
at_end = "repeat"
u_max = [4.0, 5.0]
[faults]
reaction = "hold"
sensor_limit = 10.0
dropout_limit = 2
watchdog_limit = 0.5
saturation_time = 1.0
""",
    "inline.toml": """\ufeffplant.kind = "lti"
plant . A = [[0, 1], [0, 0]]
plant.B = [[0], [1]]
plant.D = [[1, 0]]
plant.sense = "state"
controller.rate_hz = 1_000
controller.stop_decel = 2.0
card = { fault = [{kind = "offset", tick = 1, value = 0.25}, {kind = "stale", tick = 4}] }
faults.post_fault_time = 0.1 # comment
""",
    "arm.toml": """[plant]
kind = "two_link_arm"
l1 = 1.0
l2 = 0.8
m1 = 2.0
m2 = 1.5
lc1 = 0.5
payload = 0.2
viscous = [0.1, 0.1]
tau_max = inf
sub_rate = 1000
q0 = [0.3, 1.2]
[controller]
rate_hz = 100.0
""",
    "single.toml": "[plant]\nkind = 'single_integrator'\nK = 2.5\n[controller]\nrate_hz = 50\n",
}


def test_fuzz_plant_toml_reader_under_sanitizers(sanitizer_build: Path, tmp_path: Path):
    exe = sanitizer_build / "toml_fuzz"
    assert exe.exists(), f"{exe} not built (CMake target toml_fuzz with -DLQTRACK_TESTS=ON)"
    seeds = []
    for name, text in SEEDS.items():
        seeds.append(tmp_path / name)
        seeds[-1].write_bytes(text.encode("utf-8"))
    proc = subprocess.run([str(exe), "--runs", str(RUNS), "--seed", "20261216", *map(str, seeds)],
                          capture_output=True, text=True, env=SANITIZER_ENV, timeout=300)
    assert proc.returncode == 0, f"fuzz run failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-6000:]}"
    assert "ERROR: AddressSanitizer" not in proc.stderr and "runtime error" not in proc.stderr
    assert re.findall(r"^seed status (\d+)$", proc.stdout, re.M) == ["0"] * len(seeds)
    counts = {int(s): int(c) for s, c in re.findall(r"^status (\d+) (\d+)$", proc.stdout, re.M)}
    assert sum(counts.values()) == RUNS
    codes = status_codes()
    # the mutations reached every stage: syntax, keys, types, ranges, and accepted files
    for name in ("kOk", "kConfigSyntax", "kConfigUnknownKey", "kConfigType", "kConfigRange",
                 "kConfigMissingKey"):
        assert counts.get(codes[name], 0) > 0, f"no fuzz input reached {name}: {counts}"

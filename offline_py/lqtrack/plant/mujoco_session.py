"""One compiled run against MuJoCo: `lqtrack plant-mujoco` on a free loopback port, then
`lqtrack-controller --io` to it in lockstep (docs/arms.md, "`lqtrack demo ur5` against
MuJoCo"). Neither process outlives the run: the plant is stopped on every way out (an error,
a timeout, Ctrl-C), and both die with this process (PR_SET_PDEATHSIG, lqtrack.run.runner)."""

from __future__ import annotations

import json
import os
import re
import select
import signal
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from lqtrack.errors import RuntimeFault

PLANT = "lqtrack plant-mujoco"
# importing mujoco and compiling the model take seconds, more on a loaded machine
STARTUP_S = 120.0
EXIT_S = 30.0          # for the plant to exit once the controller's end frame is in
IO_TIMEOUT_S = 10.0    # the controller's wait per sample: lockstep, so only a dead plant times out
_LISTENING = re.compile(r"listening on (udp://127\.0\.0\.1:\d+)\n")


def io_counters(stderr: str, side: str) -> dict[str, Any]:
    """The `{"io": {"side": SIDE, ...}}` line a process prints at exit, or {}."""
    for line in stderr.splitlines():
        if line.startswith('{"io"'):
            try:
                io = json.loads(line)["io"]
            except (ValueError, KeyError, TypeError):
                continue
            if isinstance(io, dict) and io.get("side") == side:
                return io
    return {}


def _last_line(text: str) -> str:
    lines = [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.startswith("{")]
    return lines[-1] if lines else "no message"


def _start(cmd: list[str]) -> subprocess.Popen[str]:
    from lqtrack.run.runner import child_setup

    parent = os.getpid()
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: child_setup(parent))


def _address(proc: subprocess.Popen[str]) -> str:
    """The URL the plant printed as its first line, within STARTUP_S."""
    assert proc.stdout is not None
    ready, _, _ = select.select([proc.stdout], [], [], STARTUP_S)
    line = proc.stdout.readline() if ready else ""
    m = _LISTENING.fullmatch(line)
    if m:
        return m.group(1)
    if not ready:
        raise RuntimeFault(f"{PLANT} did not start listening within {STARTUP_S:g} s")
    err = _stop(proc)
    raise RuntimeFault(f"{PLANT} exited with status {proc.returncode} before listening: "
                       f"{_last_line(err)}")


def _stop(proc: subprocess.Popen[str]) -> str:
    """Ends the plant if it still runs (SIGTERM, then SIGKILL); returns its stderr."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        _, err = proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
    return err or ""


def run_against_mujoco(tables: Path, plant: Path, log: Path, *, model: Sequence[str],
                       frame: str, duration: float, state_log: Path | None = None,
                       options: Sequence[str] = ()) -> dict[str, dict[str, Any]]:
    """Run `tables` on lqtrack-controller --io against lqtrack plant-mujoco serving PLANT.toml
    `plant` with `model` (["--urdf", FILE] or ["--mjcf", FILE]) and its frame, `options` its
    --timestep / --integrator; writes `log` (and MuJoCo's q, q' per sample into `state_log`).
    Returns both ends' link counters. RuntimeFault, one line, if either process fails."""
    from lqtrack.run.runner import run_controller

    cmd = [sys.executable, "-m", "lqtrack.cli", "plant-mujoco", "--plant", str(plant),
           *model, "--frame", frame, *options, "--listen", "udp://127.0.0.1:0",
           "--sessions", "1", *(["--state-log", str(state_log)] if state_log else [])]
    proc = _start(cmd)
    try:
        url = _address(proc)
        try:
            done = run_controller(tables, plant, log, duration=duration,
                                  extra=["--io", url, "--io-timeout", f"{IO_TIMEOUT_S:g}"])
        except RuntimeFault as exc:
            if proc.poll() is not None and proc.returncode != 0:  # the plant's end came first
                raise RuntimeFault(f"{PLANT} exited with status {proc.returncode}: "
                                   f"{_last_line(_stop(proc))} (lqtrack-controller: {exc})"
                                   ) from None
            raise
        try:
            _, err = proc.communicate(timeout=EXIT_S)
        except subprocess.TimeoutExpired:
            raise RuntimeFault(f"{PLANT} did not exit within {EXIT_S:g} s of the run's end"
                               ) from None
        if proc.returncode != 0:
            raise RuntimeFault(f"{PLANT} exited with status {proc.returncode}: "
                               f"{_last_line(err)}")
        return {"controller": io_counters(done.stderr, "controller"),
                "plant": io_counters(err, "plant")}
    finally:
        if proc.poll() is None:
            _stop(proc)

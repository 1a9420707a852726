"""Shared fixtures: the C++ runtime's own build, with AddressSanitizer and
UndefinedBehaviorSanitizer and warnings as errors, made once per test session."""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _tool(name: str) -> str:
    """A build tool from this interpreter's environment (the test extras) or PATH."""
    here = Path(sys.executable).parent / name
    found = str(here) if here.exists() else shutil.which(name)
    if not found:
        pytest.fail(f"{name} not found: install the test extras (pip install '.[test]')")
    return found


_BUILD: dict[str, object] = {}


def _start_sanitizer_build() -> None:
    """Configure and build in one background process at low priority, its output to a file
    (see pytest_collection_modifyitems)."""
    keep = os.environ.get("LQTRACK_SANITIZER_BUILD")
    build = Path(keep) if keep else Path(tempfile.mkdtemp(prefix="lqtrack-asan-"))
    configure = [
        _tool("cmake"), "-S", str(ROOT), "-B", str(build), "-G", "Ninja",
        f"-DCMAKE_MAKE_PROGRAM={_tool('ninja')}",
        f"-DPython_EXECUTABLE={sys.executable}",
        "-DCMAKE_BUILD_TYPE=Debug",
        "-DLQTRACK_PYTHON=OFF", "-DLQTRACK_TESTS=ON",
        "-DLQTRACK_SANITIZE=ON", "-DLQTRACK_WERROR=ON",
    ]
    script = (f"{shlex.join(configure)} && "
              f"{shlex.join([_tool('cmake'), '--build', str(build), '-j', '2'])}")
    log = tempfile.TemporaryFile(mode="w+")
    _BUILD.update(dir=build, temporary=not keep, log=log, proc=subprocess.Popen(
        ["nice", "-n", "10", "sh", "-c", script], stdout=log, stderr=subprocess.STDOUT))


def pytest_collection_modifyitems(session: pytest.Session, config: pytest.Config,
                                  items: list[pytest.Item]) -> None:
    """Tests that need the sanitizer build run last, and the build starts now, in the
    background: it compiles on the core the other tests leave idle (most keep one busy)
    instead of holding the session for its few minutes."""
    needs = [it for it in items if "sanitizer_build" in getattr(it, "fixturenames", ())]
    if needs:
        items[:] = [it for it in items if it not in needs] + needs
        _start_sanitizer_build()


def pytest_unconfigure(config: pytest.Config) -> None:
    proc = _BUILD.get("proc")
    if isinstance(proc, subprocess.Popen) and proc.poll() is None:
        proc.kill()
        proc.wait()
    if _BUILD.get("temporary"):
        shutil.rmtree(str(_BUILD["dir"]), ignore_errors=True)


@pytest.fixture(scope="session")
def sanitizer_build() -> Path:
    """CMake build dir of the runtime, its C++ tests and the fuzz target under ASan+UBSan.

    Set LQTRACK_SANITIZER_BUILD to a directory to keep (and incrementally rebuild) it across runs.
    """
    proc, log = _BUILD["proc"], _BUILD["log"]
    assert isinstance(proc, subprocess.Popen)
    if proc.wait() != 0:
        log.seek(0)  # type: ignore[attr-defined]
        pytest.fail(f"sanitizer build failed (exit {proc.returncode}):\n"
                    f"{log.read()[-12000:]}")  # type: ignore[attr-defined]
    return Path(str(_BUILD["dir"]))


SANITIZER_ENV = {
    **os.environ,
    "ASAN_OPTIONS": "detect_leaks=1:abort_on_error=1:halt_on_error=1",
    "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1",
}

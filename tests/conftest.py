"""Shared fixtures: the C++ builds the tests need (the runtime under AddressSanitizer and
UndefinedBehaviorSanitizer; the core alone as a board builds it), made once per test session
in the background while the other tests run."""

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


# CMake builds the tests need, by fixture name: the options each is configured with.
BUILDS = {
    # the runtime, its C++ tests and the fuzz targets under ASan+UBSan, warnings as errors
    "sanitizer_build": ["-DCMAKE_BUILD_TYPE=Debug", "-DLQTRACK_PYTHON=OFF", "-DLQTRACK_TESTS=ON",
                        "-DLQTRACK_SANITIZE=ON", "-DLQTRACK_WERROR=ON"],
    # what a board builds: the core alone, without exceptions or RTTI (tests/test_layering.py)
    "core_only_build": ["-DLQTRACK_CORE_ONLY=ON", "-DLQTRACK_WERROR=ON",
                        "-DCMAKE_CXX_FLAGS=-fno-exceptions -fno-rtti"],
}
_RUNNING: dict[str, dict[str, object]] = {}


def _start(name: str) -> None:
    """Configure and build in one background process at low priority, its output to a file.

    LQTRACK_SANITIZER_BUILD names a directory to keep (and rebuild incrementally) the sanitizer
    build in across runs."""
    keep = os.environ.get("LQTRACK_SANITIZER_BUILD") if name == "sanitizer_build" else None
    build = Path(keep) if keep else Path(tempfile.mkdtemp(prefix=f"lqtrack-{name}-"))
    configure = [_tool("cmake"), "-S", str(ROOT), "-B", str(build), "-G", "Ninja",
                 f"-DCMAKE_MAKE_PROGRAM={_tool('ninja')}",
                 f"-DPython_EXECUTABLE={sys.executable}", *BUILDS[name]]
    script = (f"{shlex.join(configure)} && "
              f"{shlex.join([_tool('cmake'), '--build', str(build), '-j', '2'])}")
    log = tempfile.TemporaryFile(mode="w+")
    _RUNNING[name] = {"dir": build, "temporary": not keep, "log": log, "proc": subprocess.Popen(
        ["nice", "-n", "10", "sh", "-c", script], stdout=log, stderr=subprocess.STDOUT)}


def pytest_collection_modifyitems(session: pytest.Session, config: pytest.Config,
                                  items: list[pytest.Item]) -> None:
    """The builds the collected tests need start now, in the background, and those tests run
    last: the compiler works on the core the other tests leave idle (most keep one busy)
    instead of holding the session for minutes."""
    needs = {name: [it for it in items if name in getattr(it, "fixturenames", ())]
             for name in BUILDS}
    late = [it for name in BUILDS for it in needs[name]]
    items[:] = [it for it in items if it not in late] + list(dict.fromkeys(late))
    for name, users in needs.items():
        if users:
            _start(name)


def pytest_unconfigure(config: pytest.Config) -> None:
    for run in _RUNNING.values():
        proc = run["proc"]
        assert isinstance(proc, subprocess.Popen)
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if run["temporary"]:
            shutil.rmtree(str(run["dir"]), ignore_errors=True)


def _finished(name: str) -> Path:
    """The build directory once its build has finished; fails the test if the build failed."""
    run = _RUNNING[name]
    proc, log = run["proc"], run["log"]
    assert isinstance(proc, subprocess.Popen)
    if proc.wait() != 0:
        log.seek(0)  # type: ignore[attr-defined]
        pytest.fail(f"{name} failed (exit {proc.returncode}):\n"
                    f"{log.read()[-12000:]}")  # type: ignore[attr-defined]
    return Path(str(run["dir"]))


@pytest.fixture(scope="session")
def sanitizer_build() -> Path:
    """CMake build dir of the runtime, its C++ tests and the fuzz targets under ASan+UBSan."""
    return _finished("sanitizer_build")


@pytest.fixture(scope="session")
def core_only_build() -> Path:
    """CMake build dir of the core alone, built with -fno-exceptions -fno-rtti."""
    return _finished("core_only_build")


SANITIZER_ENV = {
    **os.environ,
    "ASAN_OPTIONS": "detect_leaks=1:abort_on_error=1:halt_on_error=1",
    "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1",
}

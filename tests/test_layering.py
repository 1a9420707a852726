"""The runtime's three layers (docs/architecture.md): core builds alone as a board would, and
includes point downward only (host -> emu -> core)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from conftest import ROOT

CPP = ROOT / "cpp"
LAYERS = ("core", "emu", "host")
# What each layer may include from the project: itself and the layers below it.
ALLOWED = {"core": {"core"}, "emu": {"core", "emu"}, "host": {"core", "emu", "host"}}
INCLUDE = re.compile(r'^\s*#\s*include\s+[<"]([^">]+)[">]', re.M)


def _owner() -> dict[str, str]:
    """'lqtrack/x.hpp' -> the layer whose include/ folder holds it."""
    owner = {}
    for layer in LAYERS:
        for h in (CPP / layer / "include").rglob("*.hpp"):
            name = h.relative_to(CPP / layer / "include").as_posix()
            assert name not in owner, f"{name} is declared in two layers"
            owner[name] = layer
    return owner


def test_includes_point_downward():
    owner = _owner()
    bad = []
    for layer in LAYERS:
        for f in sorted((CPP / layer).rglob("*.[ch]pp")):
            for inc in INCLUDE.findall(f.read_text()):
                target = owner.get(inc)
                if target is not None and target not in ALLOWED[layer]:
                    bad.append(f"{f.relative_to(ROOT)} includes {inc} ({target})")
    assert not bad, "\n".join(bad)


def test_core_has_no_host_facilities():
    """No file system, threads, TOML or stdio files in what a board runs."""
    banned = {"filesystem", "thread", "mutex", "fstream", "iostream", "sys/stat.h", "unistd.h",
              "sys/mman.h", "fcntl.h", "atomic", "chrono"}
    found = []
    for f in sorted((CPP / "core").rglob("*.[ch]pp")):
        text = f.read_text()
        found += [f"{f.relative_to(ROOT)}: <{inc}>" for inc in INCLUDE.findall(text)
                  if inc in banned]
        found += [f"{f.relative_to(ROOT)}: {call}" for call in ("fopen", "fread", "fwrite")
                  if re.search(rf"\b{call}\s*\(", text)]
    assert not found, "\n".join(found)


def test_core_builds_alone_without_exceptions_or_rtti(core_only_build: Path):
    # conftest.BUILDS configures it: LQTRACK_CORE_ONLY, -fno-exceptions -fno-rtti, -Werror
    libs = list(core_only_build.rglob("liblqtrack_core.a"))
    assert libs, "the core library was not built"
    # Only the core was built: nothing from emu or host.
    assert not list(core_only_build.rglob("liblqtrack_emu.a"))
    assert not list(core_only_build.rglob("liblqtrack_host.a"))


@pytest.mark.parametrize("layer", LAYERS)
def test_every_layer_has_sources(layer: str):
    assert list((CPP / layer / "src").glob("*.cpp")), f"cpp/{layer}/src is empty"

"""lqtrack: linear-quadratic optimal tracking for motion control.

The off-line half: plant models, references, the exact Riccati and adjoint solution,
and the table file that the C++ controller executes.
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING, Any

try:
    __version__ = version("lqtrack")
except PackageNotFoundError:  # running from a source tree
    __version__ = "0.0.0+source"

if TYPE_CHECKING:
    from . import plants, references
    from .solver import Solution, solve

# Loaded on first access (PEP 562): the solver imports scipy.linalg, about 0.5 s that every
# CLI start (`lqtrack --help`, `lqtrack inspect`) would otherwise pay.
# Each name -> the submodule that defines it (None: the name is a submodule itself).
_LAZY: dict[str, str | None] = {"Solution": "solver", "solve": "solver", "plants": None,
                                "references": None}

__all__ = ["Solution", "__version__", "plants", "references", "solve"]


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    module = _LAZY[name]
    if module is None:  # a submodule: importing it binds it in this namespace
        return importlib.import_module(f".{name}", __name__)
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))

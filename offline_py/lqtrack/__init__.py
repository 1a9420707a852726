"""lqtrack: linear-quadratic optimal tracking for motion control.

The off-line half: plant models, references, the exact Riccati and adjoint solution,
and the table file that the C++ controller executes.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING, Any

try:
    __version__ = version("lqtrack")
except PackageNotFoundError:  # running from a source tree
    __version__ = "0.0.0+source"

if TYPE_CHECKING:
    from .design.api import design
    from .model import plants, references
    from .solution.solver import Solution, solve

# Loaded on first access (PEP 562): the solver imports scipy.linalg, about 0.5 s that every
# CLI start (`lqtrack --help`, `lqtrack inspect`) would otherwise pay.
# Each name -> the module that is it or defines it.
_LAZY: dict[str, str] = {"Solution": "solution.solver", "solve": "solution.solver",
                         "plants": "model.plants", "references": "model.references",
                         "design": "design"}

__all__ = ["Solution", "__version__", "design", "plants", "references", "solve"]


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    module = importlib.import_module(f".{_LAZY[name]}", __name__)
    value = module if module.__name__.endswith(f".{name}") else getattr(module, name)
    globals()[name] = value
    return value


# The flat module names of releases before the subpackages (lqtrack.jobs, lqtrack.runner, ...)
# still import, as the module now in its subpackage: user scripts keep working.
_MOVED = {"plants": "model.plants", "references": "model.references",
          "solver": "solution.solver", "continuous": "solution.continuous",
          "discrete": "solution.discrete", "scan": "solution.scan", "laws": "solution.laws",
          "weights": "solution.weights", "baseline": "solution.baseline", "jobs": "job.jobs",
          "validate": "job.validate", "plant_config": "job.plant_config",
          "feasibility": "job.feasibility", "runner": "run.runner", "pipeline": "run.pipeline",
          "metrics": "report.metrics", "plots": "report.plots"}


class _MovedModules(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def find_spec(self, fullname: str, path: Any, target: Any = None) -> Any:
        head, _, tail = fullname.partition(".")
        if head != __name__ or tail not in _MOVED:
            return None
        return importlib.util.spec_from_loader(fullname, self)

    def create_module(self, spec: Any) -> Any:
        real = importlib.import_module(f"{__name__}.{_MOVED[spec.name.partition('.')[2]]}")
        spec.loader_state = real.__spec__  # the import machinery overwrites it: put it back
        return real

    def exec_module(self, module: Any) -> None:  # the real module ran when it was imported
        module.__spec__ = module.__spec__.loader_state


sys.meta_path.append(_MovedModules())


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))

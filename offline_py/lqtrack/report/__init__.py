"""From logs to results: metrics.json, the figures and the terminal table."""

from __future__ import annotations

from typing import Any

__all__ = ["motion_start", "report"]


def __getattr__(name: str) -> Any:
    # Lazy, so that importing lqtrack.report.metrics does not pull in the whole report.
    if name not in __all__:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from . import summary
    return getattr(summary, name)

"""Subcommands of the `lqtrack` CLI, one module each."""

from __future__ import annotations

from lqtrack.files import output_dir

__all__ = ["output_dir"]

"""Subcommands of the `lqtrack` CLI, one module each."""

from __future__ import annotations

from pathlib import Path

from ..errors import InputError


def output_dir(arg: str, flag: str = "-o") -> Path:
    """An output directory argument, checked before any work: an existing path must be a
    directory (a missing one is created once every input has been read)."""
    path = Path(arg)
    if path.exists() and not path.is_dir():
        raise InputError(f"{path}: {flag} names an existing file, expected a directory "
                         "(existing or to be created)")
    return path

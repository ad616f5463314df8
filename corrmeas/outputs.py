"""Output paths checked before any work: a run is never processed only to fail at the end
because its report or recording cannot be written."""

from __future__ import annotations

import os
from pathlib import Path

from corrmeas.errors import ConfigError


def check_output(path: str | os.PathLike[str], what: str) -> Path:
    """``path`` if a file can be written there: its folder exists and is writable and it
    is not itself a folder; else a one-line ConfigError naming ``what`` (the option) and
    the path."""
    p = Path(path)
    folder = p.parent
    if p.is_dir():
        raise ConfigError(f"{what} {p} is a folder, not a file")
    if not folder.is_dir():
        raise ConfigError(f"{what} {p}: the folder {folder} does not exist")
    if not os.access(folder, os.W_OK):
        raise ConfigError(f"{what} {p}: the folder {folder} is not writable")
    return p

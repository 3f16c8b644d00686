"""Locating SUMO's binaries without asking the user to set SUMO_HOME."""

from __future__ import annotations

import os
import shutil
import subprocess
from functools import cache
from pathlib import Path

from leftturn.errors import InputError


@cache
def sumo_home() -> Path:
    """SUMO_HOME of the pinned ``eclipse-sumo`` wheel, or of the environment."""
    try:
        import sumo  # the eclipse-sumo wheel: binaries and data, no bindings

        return Path(sumo.SUMO_HOME)
    except ImportError:
        env = os.environ.get("SUMO_HOME")
        if env:
            return Path(env)
    raise InputError("SUMO not found: install the project (make install) or set SUMO_HOME")


def sumo_binary(name: str) -> str:
    """Absolute path of a SUMO executable such as ``sumo`` or ``netconvert``."""
    candidate = sumo_home() / "bin" / name
    if candidate.is_file():
        return str(candidate)
    found = shutil.which(name)
    if found:
        return found
    raise InputError(f"SUMO binary {name!r} not found under {sumo_home() / 'bin'}")


@cache
def netconvert_version() -> str:
    """The version line of the netconvert that builds the networks (a cache key)."""
    try:
        out = subprocess.run(
            [sumo_binary("netconvert"), "--version"],
            capture_output=True,
            text=True,
            check=True,
            timeout=60,
        ).stdout
    except (OSError, subprocess.SubprocessError) as err:
        raise InputError(f"netconvert --version failed: {err}") from None
    return out.splitlines()[0].strip() if out.strip() else "unknown"

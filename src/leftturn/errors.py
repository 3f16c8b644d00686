"""Errors a user can act on, raised by every layer and turned into exit code 2 by the CLI."""

from __future__ import annotations

from pathlib import Path


class InputError(Exception):
    """Bad input: a config value out of range, an unknown name, a missing or corrupt file.

    The message is one line that names the field (or file) and what is allowed.
    """


class SafetyViolation(RuntimeError):
    """A controlled vehicle collided: the run is a failure, never a data point."""


def require_regular(path: Path, flag: str, what: str) -> None:
    """Refuse, in one line, a path that is there but is no regular file: a folder, a FIFO
    (opening one blocks until a writer comes: forever), a device or a socket."""
    import stat

    where = f"{flag} {path}".strip()
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise InputError(f"{where}: no such file") from None
    except OSError as err:
        raise InputError(f"{where}: cannot read it ({err.strerror})") from None
    if stat.S_ISREG(mode):
        return
    kind = (
        "a folder"
        if stat.S_ISDIR(mode)
        else "a FIFO"
        if stat.S_ISFIFO(mode)
        else "a socket"
        if stat.S_ISSOCK(mode)
        else "a device"
    )
    raise InputError(f"{where}: is {kind}, not {what}")

"""Errors a user can act on, raised by every layer and turned into exit code 2 by the CLI."""


class InputError(Exception):
    """Bad input: a config value out of range, an unknown name, a missing or corrupt file.

    The message is one line that names the field (or file) and what is allowed.
    """


class SafetyViolation(RuntimeError):
    """A controlled vehicle collided: the run is a failure, never a data point."""

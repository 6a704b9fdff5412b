"""The errors a user sees as one line: bad input, and a run stopped by the NaN guard."""
from __future__ import annotations


class ConfigError(ValueError):
    """A bad user value; the CLI prints its message as one line and exits with code 2."""


class RunFailed(RuntimeError):
    """Training stopped on a non-finite value; the message names the module. The CLI exits with 3."""


class CheckpointError(ConfigError):
    """A checkpoint that cannot be restored (broken, or of another format or state layout). A ConfigError,
    so the CLI prints it as one line and exits with code 2; its message says what broke and what to do."""

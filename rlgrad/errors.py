"""Errors that are the user's to fix: the CLI prints them as one line and exits with code 2."""


class UserError(Exception):
    """A bad config value, env id, path or flag. The message names the value and the fix."""


class ConfigError(UserError):
    """A config key or value that fails validation."""


class CheckpointError(UserError):
    """A checkpoint that is missing, corrupt, unsafe or does not fit the run."""


class TrainingDiverged(RuntimeError):
    """A loss or parameter became NaN or infinite."""


EXIT_USER_ERROR = 2
EXIT_FAILED = 1


def debugging() -> bool:
    """``--debug`` (which sets RLGRAD_DEBUG) or HYDRA_FULL_ERROR=1: show tracebacks."""
    import os

    return os.environ.get("RLGRAD_DEBUG") == "1"


def fail(message: str, code: int = EXIT_USER_ERROR):
    """Print the one-line error and exit; the single place that formats errors for users."""
    import sys

    print(f"rlgrad: error: {message}", file=sys.stderr, flush=True)
    raise SystemExit(code)

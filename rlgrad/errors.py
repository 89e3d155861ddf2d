"""Errors that are the user's to fix: the CLI prints them as one line and exits with code 2."""


class UserError(Exception):
    """A bad config value, env id, path or flag. The message names the value and the fix."""


class ConfigError(UserError):
    """A config key or value that fails validation."""


class CheckpointError(UserError):
    """A checkpoint that is missing, corrupt, unsafe or does not fit the run."""


class TrainingDiverged(RuntimeError):
    """A loss or parameter became NaN or infinite."""

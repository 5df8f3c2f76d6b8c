"""Errors that reach the user as one line, without a traceback."""


class UsageError(Exception):
    """A user mistake (bad file, bad flag, nothing to connect to): exit status 2."""


class ConfigError(UsageError):
    """A configuration file that cannot be used. The message names the file and the key."""

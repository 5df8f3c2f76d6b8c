"""Errors that reach the user as one line, without a traceback, and the exit status of each.

====  =============================================================================
  0   done: the mission ended as planned, or was stopped on request
  1   an unexpected error (a bug: the traceback is in the log)
  2   a usage error: a bad command line or configuration file (:class:`UsageError`)
  3   a runtime failure: the vehicle could not fly or stopped flying, e.g. no autopilot
      answered, it refused to arm, or its telemetry was lost in flight
      (:class:`RuntimeFailure`)
130   interrupted (Ctrl-C)
====  =============================================================================
"""

EXIT_USAGE = 2
EXIT_RUNTIME_FAILURE = 3
EXIT_INTERRUPTED = 130


class UsageError(Exception):
    """A user mistake (bad file, bad flag): exit status 2."""


class ConfigError(UsageError):
    """A configuration file that cannot be used. The message names the file and the key."""


class RuntimeFailure(Exception):
    """The job could not be done for a reason outside the command line (the autopilot
    absent, refusing or lost): exit status 3."""

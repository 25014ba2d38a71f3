"""Errors raised by the pure modules. Each message names the offending field, so a command can
print it as one line (no traceback)."""


class PcatmdError(ValueError):
    """Base class: bad input to a pcatmd computation, with a message fit for one line."""


class ConfigError(PcatmdError):
    """A configuration file or value is missing, malformed or out of range."""


class UnstableError(PcatmdError):
    """A filter, gain set or closed loop is not Schur-stable (a pole on or outside |z| = 1)."""

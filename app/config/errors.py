"""The one error type for bad input at a file or CLI boundary."""

from __future__ import annotations


class ConfigError(ValueError):
    """A configuration value is missing, malformed or out of range.

    `key` is the dotted path of the offending key (``target.base_rpy_deg``), `source` the file it came from,
    so the message names exactly what to fix.
    """

    def __init__(self, key: str, message: str, source: str | None = None):
        self.key = key
        self.source = source
        self.reason = message
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{key}: {message}" if key else f"{where}{message}")

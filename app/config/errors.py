"""The two kinds of bad input, each naming what was wrong so that whoever gave it knows what to fix.

- `ConfigError`: bad input at a file or command-line boundary (a scenario key, an option, a robot): the command
  exits 2, naming the key and the file.
- `Refusal`: a request refused at run time (a command from a browser or a script, a value a controller will not
  take): it is answered, naming the control (`Take control`, `Target roll/pitch/yaw`), and nothing changes.

Both are `InputError`s, which is what a caller that answers either way catches.
"""

from __future__ import annotations


class InputError(ValueError):
    """`key` names what was wrong (a dotted key such as ``target.base_rpy_deg``, an option, a control), `source`
    the file it came from, `reason` why."""

    def __init__(self, key: str, message: str, source: str | None = None):
        self.key = key
        self.source = source
        self.reason = message
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{key}: {message}" if key else f"{where}{message}")


class ConfigError(InputError):
    """A configuration value (a file's key, a command-line option) is missing, malformed or out of range."""


class Refusal(InputError):
    """A request refused at run time; the state is as it was before it."""

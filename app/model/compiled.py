"""Loading the compiled twins (the control core, the simulation's step, the run bookkeeping, the planner's model):
a module that was not built is an error that says how to build it, never a silent fall back to the slow path."""

from __future__ import annotations

import importlib

from app.config.errors import ConfigError


def compiled_module(name: str, what: str):
    """The built module `name` (`app.sim._sim_core`), `what` naming it for the operator."""
    try:
        return importlib.import_module(name)
    except ImportError as e:
        raise ConfigError("core", f"{what} {name} is not built ({e}): run `make` (it needs a C++17 compiler), or set "
                                  'core = "python"') from None

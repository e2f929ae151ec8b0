"""Configuration: typed dataclasses read from TOML (robots, scenarios, controller settings), validated at the
boundary, with errors that name the key; the repository's folders (`paths`). The bottom layer: it imports nothing
else of the app."""

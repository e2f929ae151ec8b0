"""Debian Chromium for the browser tests and the loop benchmark: where it is and the flags that let it render
viser's WebGL on the CPU (SwiftShader). Nothing here downloads a browser."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]


class NoBrowser(RuntimeError):
    pass


def chromium_path() -> str:
    """`ORBIT_CHROMIUM`, else `chromium` on the PATH, else /usr/bin/chromium; NoBrowser if none exists."""
    path = os.environ.get("ORBIT_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
    if not Path(path).exists():
        raise NoBrowser(f"Debian chromium not found ({path}): install it with `apt-get install chromium` "
                        "(.ci/run does) or set ORBIT_CHROMIUM to its path")
    return path


def processes_marked(name: str, value: str) -> dict[int, str]:
    """Every live process whose environment holds `name=value`, by pid: its command line. A test sets a variable
    of its own while it runs; whatever it starts (a loop process, Playwright's driver, Chromium and its renderers)
    inherits it, so what it leaves running is found even after its parent has gone."""
    entry = f"{name}={value}".encode()
    out: dict[int, str] = {}
    for environ in Path("/proc").glob("[0-9]*/environ"):
        try:
            if entry not in environ.read_bytes().split(b"\0"):
                continue
            line = (environ.parent / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:  # exited meanwhile, or not ours to read
            continue
        if line:  # an exited process waiting for its parent to read its status has no command line
            out[int(environ.parent.name)] = line.strip()
    return out


def launch(playwright):
    """A headless Chromium through Playwright, with the flags above."""
    return playwright.chromium.launch(executable_path=chromium_path(), args=CHROMIUM_FLAGS, headless=True)

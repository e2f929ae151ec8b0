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


def launch(playwright):
    """A headless Chromium through Playwright, with the flags above."""
    return playwright.chromium.launch(executable_path=chromium_path(), args=CHROMIUM_FLAGS, headless=True)

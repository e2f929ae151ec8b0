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


def processes_marked(name: str, value: str, also: tuple[str, ...] = ()) -> dict[int, str]:
    """Every live process whose environment holds `name=value`, or whose command line holds one of `also`, by pid:
    its command line. A test sets a variable of its own while it runs; what it starts (a loop process, Playwright's
    driver, Chromium) inherits it, and so is found even after its parent has gone. Chromium's zygotes, GPU process
    and renderers start with an environment of their own: they carry their browser's profile (`chromium_profiles`)."""
    entry = f"{name}={value}".encode()
    out: dict[int, str] = {}
    for proc in Path("/proc").glob("[0-9]*"):
        try:
            line = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
            if line and (any(a in line for a in also) or entry in (proc / "environ").read_bytes().split(b"\0")):
                out[int(proc.name)] = line  # (an exited process waiting for its parent has no command line)
        except (OSError, ValueError):  # exited meanwhile, or not ours to read
            continue
    return out


def chromium_profiles(lines) -> tuple[str, ...]:
    """The `--user-data-dir=` arguments in these command lines: each Chromium process carries its browser's."""
    return tuple(sorted({arg for line in lines for arg in line.split() if arg.startswith("--user-data-dir=")}))


def launch(playwright):
    """A headless Chromium through Playwright, with the flags above."""
    return playwright.chromium.launch(executable_path=chromium_path(), args=CHROMIUM_FLAGS, headless=True)

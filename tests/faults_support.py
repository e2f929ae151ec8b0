"""What the fault tests share: `orbit-teleop serve` in its own process group (as a terminal runs it), a page that
drives it, the processes below a pid, and a directory whose disk fills up (the browser helpers are
browser_support's)."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
from pathlib import Path

from tests.browser_support import type_in, wait_until

ROOT = Path(__file__).resolve().parents[1]


def children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            out.append(int(stat.parent.name))
    return out


def tree(pid: int) -> list[int]:
    out, todo = [], children(pid)
    while todo:
        p = todo.pop()
        out.append(p)
        todo.extend(children(p))
    return out


def alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def shm_of(pids) -> set[str]:
    """The /dev/shm files (shared memory, named semaphores) these processes have mapped."""
    out = set()
    for pid in pids:
        try:
            maps = Path(f"/proc/{pid}/maps").read_text()
        except OSError:
            continue
        out.update(line.split("/dev/shm/", 1)[1].split()[0] for line in maps.splitlines()
                   if "/dev/shm/" in line and "(deleted)" not in line)
    return out


def shm_left(names) -> set[str]:
    return {n for n in names if (Path("/dev/shm") / n).exists()}


class Served:
    """`orbit-teleop serve ARGS` in a new session and process group, as a terminal's foreground job is; its
    stdout and stderr go to files, read as they grow."""

    def __init__(self, tmp: Path, *args: str, env: dict | None = None):
        self.out, self.err = tmp / "serve.out", tmp / "serve.err"
        with open(self.out, "w") as out, open(self.err, "w") as err:
            self.proc = subprocess.Popen([sys.executable, "-m", "app.cli", "serve", *args], cwd=ROOT, stdout=out,
                                         stderr=err, text=True, start_new_session=True,
                                         env={**os.environ, **(env or {})})
        self.pgid = self.proc.pid
        line = wait_until(lambda: self._url_line() or self._ended(), what="serve printing its address")
        if self.proc.poll() is not None:
            raise AssertionError(f"serve exited {self.proc.returncode}: {self.stderr()}")
        self.url = line.split("open ", 1)[1].split()[0]
        self.processes = tree(self.proc.pid)

    def _url_line(self) -> str:
        return next((line for line in self.out.read_text().splitlines() if "orbit-teleop: open http" in line), "")

    def _ended(self) -> bool:
        return self.proc.poll() is not None

    def stderr(self) -> str:
        return self.err.read_text()

    def loop_pid(self) -> int:
        """The loop: the app's child that is not multiprocessing's resource tracker (the recorder is the loop's)."""
        (pid,) = [p for p in children(self.proc.pid) if "resource_tracker import main" not in cmdline(p)]
        return pid

    def recorder_pid(self) -> int:
        (pid,) = children(self.loop_pid())
        return pid

    def signal_group(self, sig: int) -> None:
        os.killpg(self.pgid, sig)

    def wait(self, timeout: float) -> int:
        return self.proc.wait(timeout)

    def left(self) -> list[str]:
        return [cmdline(p) for p in [self.proc.pid, *self.processes] if alive(p)]

    def kill(self) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.pgid, signal.SIGKILL)
        self.proc.wait(10)


def drive(page, url: str, yaw_deg: float = 30.0) -> None:
    """Take control, set a yaw goal, press Start: the robot turns."""
    page.goto(url)
    page.get_by_role("button", name="Take control").click()
    start = page.get_by_role("button", name="Start")
    wait_until(start.is_enabled, what="Start enabled (in control)")
    type_in(page, "Target yaw (deg)", str(yaw_deg))
    start.click()


SITECUSTOMIZE = '''
import builtins, errno, os
_DIR = os.path.realpath(os.environ["ORBIT_TEST_FULL_DIR"])
_LIMIT_FILE = os.environ["ORBIT_TEST_FULL_LIMIT"]
_open = builtins.open
_written = [0]


class _Full:
    def __init__(self, f):
        self._f = f

    def write(self, data):
        with _open(_LIMIT_FILE) as limit:
            free = int(limit.read())
        if _written[0] + len(data) > free:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        _written[0] += len(data)
        return self._f.write(data)

    def __getattr__(self, name):
        return getattr(self._f, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._f.close()


def _guarded_open(file, mode="r", *args, **kwargs):
    f = _open(file, mode, *args, **kwargs)
    path = os.path.realpath(os.fspath(file)) if isinstance(file, (str, os.PathLike)) else ""
    return _Full(f) if path.startswith(_DIR + os.sep) and any(c in mode for c in "wa") else f


builtins.open = _guarded_open
'''


@contextlib.contextmanager
def small_disk(tmp: Path, free_bytes: int, size_bytes: int = 8 << 20):
    """A directory whose disk holds only `free_bytes` more, the environment for processes that write into it, and
    a function that frees the space. A tmpfs of `size_bytes`, filled but for `free_bytes`, where this process may
    mount one; otherwise, in processes started with that environment, writes under the directory beyond
    `free_bytes` fail with ENOSPC as a full disk fails them (a `sitecustomize` on their path)."""
    directory = tmp / "small"
    directory.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_bytes}", "tmpfs", str(directory)],
                             capture_output=True).returncode == 0
    if mounted:
        filler = directory / ".filler"
        with open(filler, "wb") as f:
            f.write(b"\0" * (size_bytes - free_bytes))
        try:
            yield directory, {}, lambda: filler.unlink(missing_ok=True)
        finally:
            subprocess.run(["umount", "-l", str(directory)], capture_output=True)
        return
    hook = tmp / "full_disk_hook"
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(SITECUSTOMIZE)
    limit = tmp / "free_bytes"
    limit.write_text(str(free_bytes))
    env = {"PYTHONPATH": os.pathsep.join(p for p in (str(hook), os.environ.get("PYTHONPATH", "")) if p),
           "ORBIT_TEST_FULL_DIR": str(directory), "ORBIT_TEST_FULL_LIMIT": str(limit)}
    yield directory, env, lambda: limit.write_text(str(1 << 40))

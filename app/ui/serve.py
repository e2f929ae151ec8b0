"""Serving a browser app from the command line: a port checked free first, who may reach it (`access`), its address
printed, and a clean stop.

Stopping. A terminal's Ctrl-C sends SIGINT to the whole foreground process group, and `docker stop`, systemd or
`kill -- -PGID` send SIGTERM, to the app alone or to the group. The app's own processes (the loop, the recorder)
ignore both and are stopped by the app, in order: the loop, then its recorder, which finishes the open file with
its index, then the shared memory. A second Ctrl-C during that stop ends everything at once (status 130). The
exit status says why the app stopped: 0 asked to, 2 bad input, 3 the loop process died (restarting is a
supervisor's job: `docker run --restart`, systemd), 130 forced.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import sys
import tempfile
import time
from pathlib import Path

from app.config.errors import ConfigError
from app.ui.access import LOOPBACK, Access, choose_access

EXIT_FORCED = 130
MIN_FREE_BYTES = 64 << 20


def check_port_free(host: str, port: int) -> None:
    """viser would silently move to the next free port: a bookmarked address must not reach another server.
    SO_REUSEADDR, as the server itself binds: connections of a server just stopped, lingering in TIME_WAIT for a
    minute, do not make the port busy (restarting the app right away failed without it); a listener does."""
    if not 0 < port < 65536:
        raise ConfigError("--port", f"must be in 1..65535, got {port}")
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as e:
            raise ConfigError("--port", f"cannot listen on {host}:{port}: {e.strerror or e}") from None


def descendants(pid: int) -> list[int]:
    """Every process below `pid` (children first), from /proc."""
    parents: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        parents.setdefault(ppid, []).append(int(entry.name))
    out, todo = [], list(parents.get(pid, []))
    while todo:
        child = todo.pop(0)
        out.append(child)
        todo.extend(parents.get(child, []))
    return out


class _Stopping:
    """The first SIGINT or SIGTERM asks for a stop (KeyboardInterrupt in the main thread, no traceback); once the
    stop is under way, the next one forces it: every process of the app is killed and the app exits 130."""

    def __init__(self):
        self.app = None
        self.forced = False
        signal.signal(signal.SIGINT, self._first)
        signal.signal(signal.SIGTERM, self._first)

    def _first(self, signum, frame):
        signal.signal(signal.SIGINT, self._force)
        signal.signal(signal.SIGTERM, self._force)
        raise KeyboardInterrupt

    def stopping(self) -> None:
        """From here on, a signal forces the stop."""
        signal.signal(signal.SIGINT, self._force)
        signal.signal(signal.SIGTERM, self._force)

    def _force(self, signum, frame):
        print("orbit-teleop: stopping now (a second interrupt)", file=sys.stderr, flush=True)
        mine = descendants(os.getpid())
        tracker = [pid for pid in mine if _is_resource_tracker(pid)]
        for pid in mine:
            if pid not in tracker:
                try:
                    os.kill(pid, signal.SIGKILL)
                except OSError:
                    pass
        close = getattr(self.app, "release", None)
        if close is not None:
            close()  # shared memory and queues: nothing left in /dev/shm
        os._exit(EXIT_FORCED)


def _is_resource_tracker(pid: int) -> bool:
    """multiprocessing's resource tracker cleans up after the others; it exits by itself once they are gone."""
    try:
        return b"multiprocessing.resource_tracker import main" in Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return False


def serve_until_stopped(make_app, host: str, port: int, hint: str) -> int:
    """Starts a browser app on a port known to be free, prints its address, and stops it on Ctrl-C or SIGTERM;
    returns the exit status (see the module's docstring)."""
    check_port_free(host, port)
    stop = _Stopping()
    app = None
    try:
        try:
            app = make_app()
        except OSError as e:
            raise ConfigError("--port", f"cannot listen on {host}:{port}: {e.strerror or e}") from None
        stop.app = app
        local = f" (from this machine: {Access(app.access.token).url('127.0.0.1', app.port)})" \
            if host in ("0.0.0.0", "::") and getattr(app, "access", None) else ""
        print(f"orbit-teleop: open {app.url}{local} {hint}", flush=True)
        app.wait_closed()
    except KeyboardInterrupt:
        print("orbit-teleop: stopping (closing the recording first; Ctrl-C again to stop at once)", file=sys.stderr,
              flush=True)
    finally:
        stop.stopping()
        if app is not None:
            app.close()
    status = getattr(app, "exit_status", 0) if app is not None else 0
    if status:
        print(f"orbit-teleop: stopped: {app.fault}", file=sys.stderr, flush=True)
    return status


def check_record_dir(directory: Path) -> None:
    """The record directory is made and written to at the start: a directory that cannot be written is refused
    now, naming it, not when the operator presses Record; little free space is a warning."""
    try:
        directory.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=directory, prefix=".orbit-write-test-"):
            pass
    except OSError as e:
        raise ConfigError("--record-dir", f"cannot write to {directory.resolve()}: {e.strerror or e}") from None
    free = shutil.disk_usage(directory).free
    if free < MIN_FREE_BYTES:
        print(f"orbit-teleop: warning: {directory.resolve()} has only {free / (1 << 20):.1f} MiB free: a recording "
              "stops when the disk is full", file=sys.stderr)


def _announce(access: Access, host: str, what: str) -> None:
    if host not in LOOPBACK and access.token is None:
        print(f"orbit-teleop: warning: serving {what} on {host} without a token (--no-token): anyone who can "
              "reach this address on the network can use it", file=sys.stderr)


def serve(robot: str, scenario: str | None, host: str, port: int, speed: float, overrides: list[str],
          record_dir: str | None, token: str | None = None, no_token: bool = False,
          control_idle_s: float = 60.0) -> int:
    """`orbit-teleop serve`: the teleoperation app, recording into `record_dir` from the start if given."""
    from app.server.loop import LoopSpec, check_control_idle, check_speed
    from app.ui.app import TeleopApp

    check_speed(speed)
    check_control_idle(control_idle_s)
    check_port_free(host, port)
    access = choose_access(host, token, no_token)
    directory = Path(record_dir or "sessions").resolve()
    check_record_dir(directory)
    record_path = None
    if record_dir:
        from app.record.recorder import recording_name

        record_path = str(directory / recording_name(""))
        print(f"orbit-teleop: recording to {record_path}", file=sys.stderr)
    spec = LoopSpec(robot=robot, scenario=scenario, overrides=tuple(overrides), speed=speed,
                    record_dir=str(directory), record_path=record_path, control_idle_s=control_idle_s)
    _announce(access, host, "the robot")
    print(f"orbit-teleop: starting {robot} ...", file=sys.stderr, flush=True)
    t0 = time.monotonic()

    def make():
        app = TeleopApp(spec, host=host, port=port, access=access)
        print(f"orbit-teleop: ready in {time.monotonic() - t0:.1f} s", file=sys.stderr, flush=True)
        return app

    return serve_until_stopped(make, host, port,
                               "(paused at q_d: take control, set a target, press Start; Ctrl-C quits)")


def serve_replay(rec, file: str, host: str, port: int, token: str | None = None, no_token: bool = False) -> int:
    """`orbit-teleop replay FILE`: the recording played in the browser."""
    from app.ui.replay import ReplayApp

    if not rec.steps:
        raise ConfigError("FILE", f"{file} holds no control steps to replay")
    access = choose_access(host, token, no_token)
    _announce(access, host, "the replay")
    return serve_until_stopped(lambda: ReplayApp(rec, host=host, port=port, access=access), host, port,
                               f"to replay {file} (Ctrl-C quits)")

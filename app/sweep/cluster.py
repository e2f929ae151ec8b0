"""The Ray instance a sweep runs on: a local one it starts (and always stops), or a cluster it joins.

The local instance is a `ray start --head --block` in a session of its own, started by a supervisor process
(`python -m app.sweep.supervisor`) that holds the read end of a pipe from the driver. When the driver ends, in
any way, SIGKILL included, the pipe closes and the supervisor stops every process of that session: nothing the
sweep started is left running. `ray stop` is never used (it stops every Ray instance on the machine).
"""

from __future__ import annotations

import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from app.config.errors import ConfigError

ADDRESS_TIMEOUT_S = 15.0
START_TIMEOUT_S = 120.0
PORT_OPTIONS = ("node-manager-port", "object-manager-port", "dashboard-agent-listen-port", "dashboard-agent-grpc-port",
                "metrics-export-port", "runtime-env-agent-port")
HEAD_PORT_OPTIONS = ("dashboard-port",)
TOKEN_ENV = "RAY_AUTH_TOKEN_PATH"
TOKEN_VALUE_ENV = "RAY_AUTH_TOKEN"  # read before RAY_AUTH_TOKEN_PATH; the user's ~/.ray is left alone


# A worker runs one variant per CPU: its numerical libraries must not start a thread per core as well (with them,
# 2 workers on 2 cores ran each variant 1.9x slower than 1 worker did, and the sweep barely scaled).
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}

def free_port() -> int:
    with socket.socket() as s:
        s.bind(("", 0))
        return s.getsockname()[1]


def node_ip() -> str:
    """The address Ray registers this machine's node under (joining through 127.0.0.1 instead cost seconds of
    retries in ray.init)."""
    from ray._private.services import get_node_ip_address

    return get_node_ip_address()


def ray_executable() -> str:
    """The `ray` script next to this Python (the venv's), so nodes run the same installation."""
    path = Path(sys.executable).with_name("ray")
    return str(path) if path.exists() else "ray"


def node_command(temp_dir: str, num_cpus: int, head_port: int | None = None, address: str | None = None) -> list[str]:
    """`ray start --block` for a head (`head_port`) or for a node joining `address`, every port its own."""
    cmd = [ray_executable(), "start", "--block", f"--num-cpus={num_cpus}", "--disable-usage-stats",
           f"--temp-dir={temp_dir}", "--min-worker-port=0", "--max-worker-port=0",
           *(f"--{name}={free_port()}" for name in PORT_OPTIONS)]
    if head_port is not None:
        cmd += ["--head", f"--port={head_port}", "--include-dashboard=false",
                *(f"--{name}={free_port()}" for name in HEAD_PORT_OPTIONS)]
    else:
        cmd += [f"--address={address}"]
    return cmd


def session_pids(sid: int) -> list[int]:
    """Every process of session `sid` (Ray's workers put themselves in process groups of their own, but stay in
    the session)."""
    pids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                if os.getsid(int(entry)) == sid:
                    pids.append(int(entry))
            except OSError:
                pass
    return pids


def kill_session(sid: int, grace_s: float = 5.0) -> None:
    """SIGTERM to the process group and session `sid`, then SIGKILL to whatever is left after `grace_s`."""
    for sig, wait in ((signal.SIGTERM, grace_s), (signal.SIGKILL, 5.0)):
        for pid in [sid, *session_pids(sid)]:
            try:
                os.kill(pid, sig)
            except OSError:
                pass
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline:
            alive = [p for p in session_pids(sid) if not _zombie(p)]
            if not alive:
                return
            time.sleep(0.1)


def _zombie(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True


def make_token(directory: str) -> str:
    """A token file for a cluster of one's own (Ray's token authentication), for RAY_AUTH_TOKEN_PATH."""
    path = os.path.join(directory, "auth_token")
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(secrets.token_hex(32))
    return path


@dataclass
class LocalRay:
    """A local Ray head with `num_cpus` CPUs, alive while this object's supervisor's pipe is open."""

    address: str
    supervisor: subprocess.Popen
    temp_dir: str

    @classmethod
    def start(cls, num_cpus: int, env: dict[str, str] | None = None) -> LocalRay:
        """`env`: more environment for the instance's processes (Ray reads its settings from `RAY_*` names)."""
        temp_dir = tempfile.mkdtemp(prefix="orbit-sweep-ray-")
        # Ray reads a process's token once: a second instance in the same process must have the same one.
        os.environ.setdefault(TOKEN_VALUE_ENV, secrets.token_hex(32))
        env = {**{k: v for k, v in os.environ.items() if k != TOKEN_ENV}, **(env or {})}
        port = free_port()
        cmd = node_command(os.path.join(temp_dir, "ray"), num_cpus, head_port=port)
        supervisor = subprocess.Popen(
            [sys.executable, "-m", "app.sweep.supervisor", str(os.getpid()), temp_dir, *cmd],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env, text=True, start_new_session=True)
        local = cls(f"{node_ip()}:{port}", supervisor, temp_dir)
        try:
            line = _read_line(supervisor, START_TIMEOUT_S)
        except BaseException:  # Ctrl-C while Ray starts
            local.stop()
            raise
        if line.strip() != "ready":
            local.stop()
            raise RuntimeError(f"the local Ray instance did not start: {line.strip() or 'no answer'}")
        return local

    def stop(self) -> None:
        """Close the pipe: the supervisor stops the instance's session and removes its directory."""
        if self.supervisor.stdin and not self.supervisor.stdin.closed:
            self.supervisor.stdin.close()
        try:
            self.supervisor.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.supervisor.kill()
            self.supervisor.wait()


def _read_line(proc: subprocess.Popen, timeout_s: float) -> str:
    import selectors

    with selectors.DefaultSelector() as sel:
        sel.register(proc.stdout, selectors.EVENT_READ)
        if not sel.select(timeout_s):
            return ""
    return proc.stdout.readline()


def parse_address(address: str) -> tuple[str, int] | None:
    """`auto` (None) or `HOST:PORT`; anything else is a ConfigError naming --address."""
    if address == "auto":
        return None
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit() or not host or not 0 < int(port) < 65536:
        raise ConfigError("--address", f"expected auto or HOST:PORT, got {address!r}")
    return host, int(port)


def check_address(address: str) -> None:
    """A `HOST:PORT` that accepts a connection within `ADDRESS_TIMEOUT_S`, or a ConfigError naming --address."""
    if address == "auto":
        return
    host, port = parse_address(address)
    deadline = time.monotonic() + ADDRESS_TIMEOUT_S
    while True:
        try:
            with socket.create_connection((host, port), timeout=max(0.1, deadline - time.monotonic())):
                return
        except OSError as e:
            if time.monotonic() >= deadline:
                raise ConfigError("--address", f"no Ray cluster answered at {address} within "
                                               f"{ADDRESS_TIMEOUT_S:g} s ({e.strerror or e})") from None
            time.sleep(0.5)


def connect(address: str) -> None:
    """`ray.init` on a running cluster; no answer within the timeout is a ConfigError naming --address."""
    import ray

    check_address(address)
    try:
        ray.init(address=address, include_dashboard=False, log_to_driver=False, logging_level="WARNING",
                 configure_logging=True, runtime_env={"env_vars": WORKER_ENV})
    except (ConnectionError, RuntimeError, ValueError) as e:
        raise ConfigError("--address", f"cannot join the Ray cluster at {address}: {e}") from None


def check_versions(versions: dict[str, str], expected: str, key: str = "--address") -> None:
    """Every node (by id) runs `expected` (the driver's orbit-teleop version), or the sweep stops (exit 2)."""
    other = {node: v for node, v in versions.items() if v != expected}
    if other:
        listing = ", ".join(f"node {node[:8]}: {v}" for node, v in sorted(other.items()))
        raise ConfigError(key, f"every node must run the driver's orbit-teleop {expected}; {listing}")


def node_versions() -> dict[str, str]:
    """Ask each alive node, with a task pinned to it, which orbit-teleop version it runs."""
    import ray
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    from app.sweep.task import node_version

    remote = ray.remote(num_cpus=0)(node_version)
    versions: dict[str, str] = {}
    for attempt in range(3):
        # A node that has just died is listed alive until the cluster notices: its pinned task is unschedulable,
        # and the nodes are listed again.
        nodes = [n["NodeID"] for n in ray.nodes() if n["Alive"] and n["NodeID"] not in versions]
        refs = {n: remote.options(scheduling_strategy=NodeAffinitySchedulingStrategy(n, soft=False)).remote()
                for n in nodes}
        gone = False
        for n, ref in refs.items():
            try:
                versions[n] = ray.get(ref, timeout=120)["version"]
            except (ray.exceptions.TaskUnschedulableError, ray.exceptions.NodeDiedError):
                if attempt == 2:
                    raise
                gone = True
        if not gone:
            break
        time.sleep(1.0)
    return versions


def remove_dir(path: str) -> None:
    shutil.rmtree(path, ignore_errors=True)

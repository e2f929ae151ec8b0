"""When things fail, as an operator meets them: Ctrl-C and SIGTERM to the whole process group, a loop or a recorder
killed, a full disk, bad clients. Whatever fails, the operator is told at once, nothing already recorded is lost,
and the server either keeps working or exits non-zero, saying why."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from app.config.errors import ConfigError
from app.record.mcap_file import read_recording
from tests import browser_support
from tests.browser_support import notifications, wait_until
from tests.faults_support import ROOT, Served, alive, drive, shm_left, shm_of, small_disk

own_processes = browser_support.own_processes  # the module's fixtures: nothing it starts outlives it
browser = browser_support.browser
new_context = browser_support.new_context


@pytest.fixture
def page(new_context):
    return new_context().new_page()


@pytest.fixture
def served(tmp_path):
    started: list[Served] = []

    def start(*args, env=None) -> Served:
        s = Served(tmp_path, "--port", str(_free_port()), *args, env=env)
        started.append(s)
        return s

    yield start
    for s in started:
        s.kill()


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def recorded(directory, newest: bool = False, steps: int = 50) -> None:
    """Waits until the recording (the newest one) holds `steps` control steps on disk (it flushes every second)."""
    def grown():
        files = sorted(directory.glob("*.mcap"), key=os.path.getmtime)
        return files and len(read_recording(files[-1 if newest else 0]).steps) >= steps
    wait_until(grown, what=f"a recording in {directory} with {steps} steps")


def _recording(directory):
    (path,) = list(directory.glob("session-*.mcap"))
    return read_recording(path)


def test_ctrl_c_to_the_group_stops_everything_cleanly(served, page, tmp_path):
    """A terminal's Ctrl-C reaches every process of the group: the app stops them in order."""
    app = served("--record-dir", str(tmp_path / "rec"))
    drive(page, app.url)
    recorded(tmp_path / "rec")
    shared = shm_of([app.proc.pid, *app.processes])
    assert shared, "the loop's channel is shared memory"
    app.signal_group(signal.SIGINT)
    assert app.wait(30) == 0
    err = app.stderr()
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    wait_until(lambda: not app.left(), timeout=10, what="every process of the group gone")
    assert not shm_left(shared), "nothing of the app left in /dev/shm"
    rec = _recording(tmp_path / "rec")
    assert rec.complete and rec.steps, "the open recording was closed with its index"


@pytest.mark.parametrize("to_group", [True, False], ids=["group", "process"])
def test_sigterm_stops_everything_cleanly_within_docker_stops_10_s(served, tmp_path, to_group):
    """`docker stop`, systemd, `kill`: SIGTERM to the app or to its group. (Paused all along: its recording holds no
    step, and is not kept.)"""
    app = served("--record-dir", str(tmp_path / "rec"))
    shared = shm_of([app.proc.pid, *app.processes])
    started = time.monotonic()
    if to_group:
        app.signal_group(signal.SIGTERM)
    else:
        app.proc.send_signal(signal.SIGTERM)
    assert app.wait(30) == 0
    assert time.monotonic() - started < 10, "docker stop kills after 10 s"
    assert "Traceback" not in app.stderr()
    wait_until(lambda: not app.left(), timeout=10, what="every process of the group gone")
    assert not shm_left(shared)
    assert "nothing recorded" in app.stderr() and not list((tmp_path / "rec").glob("*.mcap"))


def test_a_second_ctrl_c_during_the_stop_ends_it_at_once(served, tmp_path):
    app = served("--record-dir", str(tmp_path / "rec"))
    loop = app.loop_pid()
    os.kill(loop, signal.SIGSTOP)  # a loop that does not stop in time: the stop waits for it
    try:
        app.signal_group(signal.SIGINT)
        wait_until(lambda: "stopping" in app.stderr(), timeout=30, what="the stop under way")
        started = time.monotonic()
        app.signal_group(signal.SIGINT)
        assert app.wait(10) == 130
        assert time.monotonic() - started < 3.0
    finally:
        if alive(loop):
            os.kill(loop, signal.SIGCONT)
    wait_until(lambda: not [p for p in app.processes if alive(p) and "resource_tracker import main" not in _cmd(p)],
               timeout=5, what="nothing of the group left")
    assert "Traceback" not in app.stderr()


def _cmd(pid: int) -> str:
    from tests.faults_support import cmdline

    return cmdline(pid)


def test_a_dead_loop_is_told_to_the_browser_and_serve_exits_3(served, page, tmp_path):
    app = served("--record-dir", str(tmp_path / "rec"))
    drive(page, app.url)
    recorded(tmp_path / "rec")
    os.kill(app.loop_pid(), signal.SIGKILL)  # as the kernel's OOM killer would
    wait_until(lambda: any("loop stopped" in n for n in notifications(page)), timeout=30,
               what="the browser told that the loop is gone")
    assert app.wait(30) == 3
    err = app.stderr()
    assert "killed by SIGKILL" in err and "closed with its index" in err, err
    assert _recording(tmp_path / "rec").complete


def test_a_dead_recorder_is_told_and_a_new_one_records(served, page, tmp_path):
    app = served("--record-dir", str(tmp_path / "rec"))
    drive(page, app.url)
    recorded(tmp_path / "rec")
    os.kill(app.recorder_pid(), signal.SIGKILL)
    wait_until(lambda: any("Recording failed" in n and "recorder process was killed" in n for n in notifications(page)),
               timeout=30, what="the operator told that the recording stopped")
    page.get_by_role("button", name="Record").click()  # a new recorder
    wait_until(lambda: len(list((tmp_path / "rec").glob("*.mcap"))) == 2, what="a second recording")
    recorded(tmp_path / "rec", newest=True)  # the new recorder writes the steps


def test_a_full_disk_stops_the_recording_and_the_loop_queues_no_more(tmp_path):
    """In-process, to read what the loop queues; the disk fills in a second."""
    from app.server import commands as cmd
    from app.server.loop import LoopProcess, LoopSpec

    with small_disk(tmp_path, free_bytes=200 << 10) as (directory, env, free_space):
        saved = {k: os.environ.get(k) for k in env}
        os.environ.update(env)
        try:
            with LoopProcess(LoopSpec(robot="g1", speed=4.0, record_dir=str(directory),
                                      record_path=str(directory / "full.mcap"))) as loop:
                assert loop.request(cmd.SetOrientationTarget((0.0, 0.0, 1.0))).ok
                assert loop.request(cmd.Start()).ok
                snap = loop.wait_for(lambda s: s.recording_error, timeout=120)
                assert "no space left on device" in snap.recording_error and snap.recording == ""
                queued = snap.recording_queued
                t = loop.wait_for(lambda s: s.t > snap.t + 1.0, timeout=60)
                assert t.recording_queued == queued, "nothing more is queued for a recorder that failed"
                assert read_recording(directory / "full.mcap").steps, "what was written stays readable"
                free_space()
                reply = loop.request(cmd.StartRecording("again"))
                assert reply.ok, reply.message
                loop.wait_for(lambda s: s.recording_queued > queued + 5 and not s.recording_error, timeout=60)
                assert loop.request(cmd.StopRecording()).ok
                done = wait_until(lambda: [f for f in loop.finished_recordings() if f[0].endswith("again.mcap")],
                                  what="the new recording closed")
                assert done[0][1], done
            assert read_recording(directory / "again.mcap").complete
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v


def test_a_headless_run_on_a_full_disk_still_writes_its_results(tmp_path):
    with small_disk(tmp_path, free_bytes=400 << 10) as (directory, env, _):
        done = subprocess.run([sys.executable, "-m", "app.cli", "run", "scenarios/g1_yaw_90.toml", "--quiet",
                               "--set", "duration_s=10", "--record", str(directory / "run.mcap"), "--out",
                               str(tmp_path / "out")], cwd=ROOT, capture_output=True, text=True, timeout=300,
                              env={**os.environ, **env})
        assert done.returncode == 2, done.stderr
        errors = [line for line in done.stderr.splitlines() if line.startswith("orbit-teleop: error:")]
        assert len(errors) == 1 and "run.mcap" in errors[0] and "no space left on device" in errors[0], done.stderr
        assert "Traceback" not in done.stderr
        assert json.loads((tmp_path / "out" / "summary.json").read_text())["steps"] == 1000
        assert (tmp_path / "out" / "trajectory.npz").is_file()
        assert read_recording(directory / "run.mcap").steps, "what was written before the disk filled is readable"


def test_a_record_dir_that_cannot_be_written_is_refused_at_start(tmp_path, monkeypatch, capsys):
    from app.cli import main
    from app.ui import serve

    blocked = tmp_path / "a_file"
    blocked.write_text("not a directory")
    assert main(["serve", "--port", str(_free_port()), "--record-dir", str(blocked / "sessions")]) == 2
    assert f"--record-dir: cannot write to {blocked / 'sessions'}" in capsys.readouterr().err
    monkeypatch.setattr(serve.shutil, "disk_usage", lambda _: type("U", (), {"free": 10 << 20})())
    serve.check_record_dir(tmp_path / "ok")
    assert "has only 10.0 MiB free" in capsys.readouterr().err


# --- who may connect --------------------------------------------------------------------------------------------

TOKEN = "t0k3n-for-the-tests-only-0123456789"


@pytest.fixture(scope="module")
def gated(tmp_path_factory):
    """The app with a token, as `serve --host 0.0.0.0` gives it (bound to loopback here)."""
    from app.server.loop import LoopSpec
    from app.ui.access import Access
    from app.ui.app import TeleopApp

    app = TeleopApp(LoopSpec(robot="g1"), port=_free_port(), access=Access(TOKEN))
    yield app
    app.close()


def _get(port: int, path: str, headers: dict | None = None):
    import http.client

    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
    conn.request("GET", path, headers=headers or {})
    r = conn.getresponse()
    body = r.read()
    conn.close()
    return r.status, dict(r.getheaders()), body


def _upgrade(port: int, headers: dict) -> int:
    """The status of a websocket upgrade, asked as viser's own client asks it (its subprotocol)."""
    import viser
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    try:
        with connect(f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"],
                     additional_headers=headers, open_timeout=30):
            return 101
    except InvalidStatus as e:
        return e.response.status_code


def test_a_token_is_needed_for_the_page_and_the_websocket(gated):
    port = gated.port
    assert gated.url.endswith(f":{port}/?token={TOKEN}")
    assert _get(port, "/")[0] == 403
    assert _get(port, "/?token=wrong")[0] == 403
    status, headers, _ = _get(port, f"/?token={TOKEN}")
    assert status == 302 and headers["Location"] == "/", "the token goes into a cookie, out of the address bar"
    cookie = headers["Set-Cookie"].split(";")[0]
    assert "HttpOnly" in headers["Set-Cookie"] and cookie == f"orbit_teleop_token={TOKEN}"
    assert _get(port, "/", {"Cookie": cookie})[0] == 200
    assert _upgrade(port, {}) == 403
    assert _upgrade(port, {"Cookie": "orbit_teleop_token=wrong"}) == 403
    assert _upgrade(port, {"Cookie": cookie}) == 101
    assert _upgrade(port, {"Cookie": cookie, "Origin": "http://evil.example"}) == 403


def test_on_loopback_no_token_but_no_foreign_page():
    from websockets.datastructures import Headers
    from websockets.http11 import Request

    from app.ui.access import Access

    def check(path, **headers):
        refused = Access(None).check(Request(path, Headers(headers)))
        return 200 if refused is None else refused.status_code

    assert check("/", Host="127.0.0.1:8080") == 200
    upgrade = {"Upgrade": "websocket", "Host": "127.0.0.1:8080"}
    assert check("/", **upgrade) == 200, "a script (no Origin) may connect"
    assert check("/", **upgrade, Origin="http://127.0.0.1:8080") == 200
    assert check("/", **upgrade, Origin="https://example.com") == 403, "another site's page may not drive it"
    assert check("/", **upgrade, Origin="http://127.0.0.1:9999") == 403, "nor a page of another port"


def test_off_loopback_serve_prints_a_reachable_url_with_a_token(tmp_path, monkeypatch):
    import socket

    from app.ui.access import choose_access

    access = choose_access("0.0.0.0", None, False)
    assert access.token and len(access.token) >= 24
    assert access.url("0.0.0.0", 8080) == f"http://{socket.gethostname()}:8080/?token={access.token}"
    monkeypatch.setenv("ORBIT_TELEOP_TOKEN", TOKEN)
    assert choose_access("0.0.0.0", None, False).token == TOKEN, "the container takes the variable"
    assert choose_access("0.0.0.0", None, True).token is None, "--no-token opts out"
    assert choose_access("127.0.0.1", None, False).token == TOKEN, "a given token is asked for on loopback too"
    monkeypatch.delenv("ORBIT_TELEOP_TOKEN")
    assert choose_access("127.0.0.1", None, False).token is None
    with pytest.raises(ConfigError, match="--token"):
        choose_access("0.0.0.0", "short", False)


def test_garbage_on_the_socket_leaves_the_app_driving(gated, page):
    """200 connections of random bytes, unbalanced JSON and malformed message packs; then a page drives."""
    import random
    import socket

    import msgpack
    import viser
    from websockets.sync.client import connect

    rng = random.Random(0)
    cookie = {"Cookie": f"orbit_teleop_token={TOKEN}"}
    for k in range(200):
        kind = k % 4
        if kind == 0:  # not even HTTP
            with socket.create_connection(("127.0.0.1", gated.port), timeout=10) as s:
                s.sendall(rng.randbytes(rng.randint(1, 4096)))
        else:
            try:
                with connect(f"ws://127.0.0.1:{gated.port}", subprotocols=[f"viser-v{viser.__version__}"],
                             additional_headers=cookie, open_timeout=30, close_timeout=2) as ws:
                    if kind == 1:
                        ws.send('{"type": "GuiUpdateMessage", "updates": {')
                    elif kind == 2:
                        ws.send(rng.randbytes(rng.randint(1, 2048)))
                    else:
                        ws.send(msgpack.packb({"type": "GuiUpdateMessage", "uuid": rng.random(),
                                               "updates": [1, 2, {"value": None}]}))
            except Exception:  # the server may close on garbage: that is its right, as long as it serves on
                pass
    page.goto(f"http://127.0.0.1:{gated.port}/?token={TOKEN}")
    page.get_by_role("button", name="Take control").click()
    wait_until(lambda: gated.loop.latest().operator != "", what="a page in control after the garbage")
    page.get_by_role("button", name="Start").click()
    t0 = gated.loop.latest().t
    wait_until(lambda: gated.loop.latest().t > t0 + 0.5, what="the robot driven after the garbage")
    assert gated.loop.alive

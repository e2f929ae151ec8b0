"""The app in a real browser: Debian Chromium (never a downloaded one) driven by Playwright.

The app runs in this process (its loop in its own process, as in `orbit-teleop serve`); the browser talks to it
over its websocket like any user's. Screenshots and the measured latency go to test-artifacts/browser/.

Isolation: a page left open keeps rendering viser's WebGL on the CPU (SwiftShader), and a live app keeps its loop
stepping at real-time priority. So the live app and its operator's page belong to `TestLiveApp` alone and end with
it; every other page lives in a context that its test closes; the module checks that nothing it started is left.
Every wait is on a condition; UI_TIMEOUT_S only bounds how long a condition may take on a slow, loaded machine.
"""

from __future__ import annotations

import json
import os
import re
import time
from pathlib import Path

import numpy as np
import pytest
from playwright.sync_api import expect

from app.model.frames import rotation_from_wxyz
from app.server import commands as cmd
from app.server.loop import LoopSpec
from app.tools.browser import NoBrowser, chromium_path, chromium_profiles, launch, processes_marked
from app.ui.world_view import free_port

ARTIFACTS = Path(__file__).resolve().parents[1] / "test-artifacts" / "browser"
VIEWPORT = {"width": 1200, "height": 780}
UI_TIMEOUT_S = 120.0
UI_TIMEOUT_MS = UI_TIMEOUT_S * 1e3
MARKER = "ORBIT_BROWSER_TESTS"  # in the environment of every process this module starts
# Started once per interpreter by multiprocessing's shared memory, idle, and meant to outlive any one module.
RESIDENT = ("multiprocessing.resource_tracker",)


@pytest.fixture(scope="module", autouse=True)
def own_processes():
    """Set up first, torn down last: once the module's fixtures are gone, no process it started may remain.
    Its processes inherit MARKER (set only while the module runs), or, Chromium's, carry a profile in `also`."""
    own = {"value": f"{os.getpid()}-{time.monotonic_ns()}", "also": ()}
    saved = os.environ.get(MARKER)
    os.environ[MARKER] = own["value"]
    try:
        yield own
    finally:
        if saved is None:
            del os.environ[MARKER]
        else:
            os.environ[MARKER] = saved

    def left():
        return {pid: line for pid, line in processes_marked(MARKER, own["value"], own["also"]).items()
                if pid != os.getpid() and not any(r in line for r in RESIDENT)}

    try:
        wait_until(lambda: not left(), timeout=30, what="every process this module started exiting")
    except AssertionError:
        pytest.fail(f"left running after tests/test_browser.py: {left()}", pytrace=False)


@pytest.fixture(scope="module")
def browser(own_processes):
    from playwright.sync_api import sync_playwright

    try:
        chromium_path()
    except NoBrowser as e:
        pytest.fail(str(e), pytrace=False)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as p:
        b = launch(p)
        own_processes["also"] = chromium_profiles(processes_marked(MARKER, own_processes["value"]).values())
        assert own_processes["also"], "Chromium's profile is not on its command line: its renderers would go unseen"
        yield b
        b.close()


@pytest.fixture
def new_context(browser):
    """Browser contexts for one test, closed when it ends (even failed); the browser is left as the test found it."""
    before = list(browser.contexts)
    opened = []

    def make():
        context = browser.new_context(viewport=VIEWPORT)
        context.set_default_timeout(UI_TIMEOUT_MS)
        opened.append(context)
        return context

    yield make
    for context in opened:
        context.close()
    assert browser.contexts == before, "a page of this test is still open"


@pytest.fixture(scope="class")
def app(tmp_path_factory):
    from app.ui.app import TeleopApp

    teleop = TeleopApp(LoopSpec(robot="g1", speed=1.0, record_dir=str(tmp_path_factory.mktemp("sessions"))),
                       port=free_port())
    yield teleop
    teleop.close()
    assert not teleop.loop.alive, "the loop process outlived its app"


@pytest.fixture(scope="class")
def page(app, browser):
    """The operator's page: every request that leaves this machine is blocked and recorded."""
    context = browser.new_context(viewport=VIEWPORT)
    context.set_default_timeout(UI_TIMEOUT_MS)
    external: list[str] = []

    def guard(route):
        host = route.request.url.split("/")[2].split(":")[0] if "://" in route.request.url else ""
        if host in ("127.0.0.1", "localhost", ""):
            route.continue_()
        else:
            external.append(route.request.url)
            route.abort()

    try:
        context.route("**/*", guard)
        pg = context.new_page()
        pg.external_requests = external
        pg.goto(app.url)
        pg.get_by_role("button", name="Take control").wait_for()
        yield pg
    finally:
        context.close()


def field(page, label: str):
    """viser labels are not linked to their inputs: find the row by its label, then its input."""
    return page.locator("div.mantine-Flex-root", has=page.locator("label", has_text=label)).locator("input").first


def status(page, label: str) -> str:
    return field(page, label).input_value()


def wait_status(page, label: str, predicate, timeout: float = UI_TIMEOUT_S) -> str:
    deadline = time.monotonic() + timeout
    value = ""
    while time.monotonic() < deadline:
        value = status(page, label)
        try:
            if predicate(value):
                return value
        except ValueError:
            pass
        time.sleep(0.1)
    raise AssertionError(f"{label!r} is {value!r} after {timeout} s")


def wait_until(predicate, timeout: float = UI_TIMEOUT_S, what: str = "condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.02)
    raise AssertionError(f"{what} not met within {timeout} s")


def frames_drawn(page, n: int = 10) -> None:
    """Waits for the page to draw `n` more frames: what the server sent before is on screen, however slow the page."""
    page.evaluate("n => new Promise(done => { const tick = k => k ? requestAnimationFrame(() => tick(k - 1)) "
                  ": done(); tick(n); })", n)


def frames_published_after(app, t_wall: float) -> list[bool]:
    """Whether the robot moved, for each frame the publisher drew after `t_wall`."""
    return [moved for t, moved in list(app.published) if t > t_wall]


def notifications(page) -> list[str]:
    return page.locator(".mantine-Notification-root").all_inner_texts()


def screen_position(app, page, p_world: np.ndarray, client_index: int = 0) -> tuple[float, float]:
    """Where a world point appears in the page, through that client's viser camera (OpenCV axes)."""
    clients = sorted(app.server.get_clients().items())
    cam = clients[client_index][1].camera
    p_c = rotation_from_wxyz(cam.wxyz).T @ (np.asarray(p_world) - np.asarray(cam.position))
    box = page.locator("canvas").first.bounding_box()
    f = 0.5 * box["height"] / np.tan(0.5 * cam.fov)
    return box["x"] + 0.5 * box["width"] + f * p_c[0] / p_c[2], box["y"] + 0.5 * box["height"] + f * p_c[1] / p_c[2]


def take_control(app, page) -> None:
    if app.loop.latest().operator == "":
        page.get_by_role("button", name="Take control").click()
        wait_until(lambda: app.loop.latest().operator != "", what="taking control")
    expect(page.get_by_role("button", name="Start")).to_be_enabled(timeout=UI_TIMEOUT_MS)


def feature_goal_applied(app):
    """The loop's snapshot once it holds the last desired image points sent (a drag's last update)."""
    sent = [c for _, c in list(app.commands_received) if isinstance(c, cmd.SetFeatureTarget)]
    snap = app.loop.latest()
    return snap if sent and np.allclose(snap.s_goal, sent[-1].s_d, atol=1e-12) else None


class TestLiveApp:
    """One live app and its operator's page, shared by these tests in order (as one operator's session); both end
    with the class, before any other test of the module runs."""

    def test_page_loads_offline(self, app, page):
        assert page.get_by_role("button", name="Take control").is_enabled()
        assert page.locator("canvas").count() >= 1
        assert status(page, "Run state") == "paused"
        assert page.external_requests == [], page.external_requests
        page.screenshot(path=str(ARTIFACTS / "01_loaded.png"))

    def test_target_yaw_then_start_converges_and_latency(self, app, page):
        take_control(app, page)
        q_before = app.loop.latest().q.copy()
        yaw = field(page, "Target yaw (deg)")
        t_typed = time.time()
        yaw.fill("30")
        wait_until(lambda: any(t > t_typed for t, _ in list(app.commands_received)), what="the target sent")
        applied = app.loop.wait_for(lambda s: abs(np.degrees(s.goal_rpy[2]) - 30.0) < 1e-9, timeout=UI_TIMEOUT_S)
        wait_until(lambda: any(t > applied.wall_time for t, _ in list(app.published)),
                   what="the publisher drawing the snapshot that holds the target")
        s = app.loop.latest()
        assert s.run_state == "paused"
        np.testing.assert_array_equal(s.q, q_before, err_msg="paused: a target alone moves nothing")
        assert app.first_motion_after(t_typed) is None, "paused: a target alone moves nothing"
        page.get_by_role("button", name="Start").click()
        wait_status(page, "Orientation error (deg)", lambda v: float(v) < 1.0)
        s = app.loop.latest()
        assert np.degrees(s.goal_rpy[2]) == pytest.approx(30.0)
        assert s.min_distance >= s.gains["d_s"] - 1e-3
        page.screenshot(path=str(ARTIFACTS / "02_yaw_30.png"))

        # Latency: running and at rest (after Reset, at q_d), from typing a new target to the first frame that moves.
        page.get_by_role("button", name="Reset").click()
        wait_status(page, "Run state", lambda v: v == "paused")
        page.get_by_role("button", name="Start").click()
        wait_status(page, "Run state", lambda v: v.startswith("running"))
        t_running = time.time()
        wait_until(lambda: len(frames_published_after(app, t_running)) >= 10, what="10 frames drawn while running")
        assert not any(frames_published_after(app, t_running)), "at rest at q_d, nothing moves before a target"
        t0 = page.evaluate("Date.now() / 1000")
        yaw.fill("45")
        t_motion = wait_until(lambda: app.first_motion_after(t0), what="the robot moving")
        t_command = next(t for t, c in list(app.commands_received) if t > t0)
        latency = {"target_to_first_moving_frame_ms": 1e3 * (t_motion - t0),
                   "target_to_command_received_ms": 1e3 * (t_command - t0)}
        (ARTIFACTS / "latency.json").write_text(json.dumps(latency, indent=2) + "\n")
        assert 0.0 < latency["target_to_first_moving_frame_ms"] < 1000.0, latency
        wait_status(page, "Orientation error (deg)", lambda v: float(v) < 1.0)

    def test_nan_in_a_target_field_is_refused(self, app, page):
        before = app.loop.latest().goal_rpy.copy()
        yaw = field(page, "Target yaw (deg)")
        last_valid = yaw.input_value()
        assert float(last_valid) == pytest.approx(np.degrees(before[2]), abs=1e-6)
        yaw.fill("nan")
        wait_until(lambda: any("Target yaw (deg)" in n and "not a finite number" in n for n in notifications(page)),
                   what="a refusal notification")
        wait_until(lambda: yaw.input_value() == last_valid, what="the field back to its last valid value")
        np.testing.assert_array_equal(app.loop.latest().goal_rpy, before)
        pitch = field(page, "Target pitch (deg)")
        pitch.fill("1e999")
        wait_until(lambda: any("Target pitch (deg)" in n for n in notifications(page)), what="refusing an infinite "
                                                                                             "pitch")
        np.testing.assert_array_equal(app.loop.latest().goal_rpy, before)

    def test_second_browser_is_read_only(self, app, page, new_context):
        context = new_context()
        other = context.new_page()
        other.goto(app.url)
        other.get_by_role("button", name="Take control").wait_for()
        wait_until(lambda: other.locator("text=Read-only").count() > 0, what="the watcher told it is read-only")
        expect(other.get_by_role("button", name="Take control")).to_be_disabled(timeout=UI_TIMEOUT_MS)
        for name in ("Start", "Pause", "Stop", "Reset", "Step"):
            expect(other.get_by_role("button", name=name)).to_be_disabled(timeout=UI_TIMEOUT_MS)
        expect(field(other, "Target yaw (deg)")).to_be_disabled(timeout=UI_TIMEOUT_MS)
        assert status(other, "Orientation error (deg)") != ""
        operator = app.loop.latest().operator
        other.screenshot(path=str(ARTIFACTS / "03_read_only.png"))
        watchers = set(app.panels) - {int(operator)}
        context.close()
        wait_until(lambda: not watchers & set(app.panels), what="the server seeing the watcher leave")
        # Commands are applied in order: once this one is answered, the watcher's departure has been applied.
        assert app.loop.request(cmd.ClientGone(), sender="probe", timeout=UI_TIMEOUT_S).ok
        s = app.loop.latest()
        assert s.operator == operator and s.run_state == "running", "a watcher leaving changes nothing"

    def test_drag_a_feature_marker_and_servo(self, app, page):
        take_control(app, page)
        page.get_by_role("button", name="Reset").click()  # from q_d, with the joints' whole ranges ahead
        wait_until(lambda: app.loop.latest().run_state == "paused", what="reset")
        page.get_by_role("button", name="Start").click()
        mode = field(page, "Mode")
        mode.click()
        page.get_by_role("option", name="Visual servoing").click()
        wait_until(lambda: app.loop.latest().mode == "visual_servoing", what="visual servoing mode")
        start_goal = app.loop.latest().s_goal.copy()
        layer = app.camera_layer
        wait_until(lambda: layer.goal_px is not None and np.allclose(layer.goal_px, app.camera.to_pixels(start_goal)),
                   what="the markers on the seeded goal")
        frames_drawn(page)
        marker = layer.markers[0]
        p_world = layer.panel_t + layer.panel_R @ np.asarray(marker.position)
        u, v = screen_position(app, page, p_world)
        page.keyboard.down("Shift")
        page.mouse.move(u, v)
        page.mouse.down()
        for k in range(1, 6):
            page.mouse.move(u + 1.0 * k, v + 0.5 * k)
            frames_drawn(page, 3)
        page.mouse.up()
        page.keyboard.up("Shift")

        def goal_moved():
            snap = app.loop.latest()
            return snap if np.max(np.abs(snap.s_goal - start_goal)) > 0.01 else None

        s = wait_drag_applied(app, layer, goal_moved, "the dragged goal reaching the loop")
        shift = s.s_goal - start_goal
        np.testing.assert_allclose(shift, np.tile(shift[0], (4, 1)), atol=1e-9,
                                   err_msg="Shift moves the whole pattern")
        assert np.all(app.camera.in_image(s.s_goal, 9.9))
        initial = float(np.linalg.norm(shift))  # the error the drag opened (at the drag's start the robot was on goal)
        # A shifted pattern is not exactly a view the floating robot can take (its camera cannot translate freely
        # about the fixed CoM): the error falls to a few per cent of the shift, then crawls.
        print("drag shift", shift[0], "initial error", initial)
        wait_status(page, "Feature error", lambda v: float(v) < 0.15 * initial)
        s = app.loop.latest()
        assert s.min_distance >= s.gains["d_s"] - 1e-3
        page.screenshot(path=str(ARTIFACTS / "04_servoing.png"))

        # One marker alone (no modifier): only that point's goal moves, and the robot servos toward it.
        before_goal = s.s_goal.copy()
        wait_until(lambda: np.allclose(layer.goal_px, app.camera.to_pixels(before_goal)),
                   what="the markers on the new goal")
        frames_drawn(page)
        marker = layer.markers[2]
        u, v = screen_position(app, page, layer.panel_t + layer.panel_R @ np.asarray(marker.position))
        page.mouse.move(u, v)
        page.mouse.down()
        for k in range(1, 5):
            page.mouse.move(u - 1.0 * k, v)
            frames_drawn(page, 3)
        page.mouse.up()

        def one_point_moved():
            snap = app.loop.latest()
            return snap if np.max(np.abs(snap.s_goal - before_goal)) > 0.005 else None

        s = wait_drag_applied(app, layer, one_point_moved, "the dragged point reaching the loop")
        moved = np.flatnonzero(np.max(np.abs(s.s_goal - before_goal), axis=1) > 1e-12)
        assert moved.tolist() == [2], f"only the dragged point moves, not {moved.tolist()}"
        # Four points move rigidly with the camera: one point moved alone is mostly not a view the robot can take,
        # so it servos to the nearest one it can (measured: 3.8 % of the error it opened), not onto it.
        at_drag = float(np.linalg.norm(s.s - s.s_goal))
        wait_status(page, "Feature error", lambda v: float(v) < 0.985 * at_drag)

    def test_record_a_session_download_it_and_replay_it_identically(self, app, page):
        from app.record.mcap_file import read_recording
        from app.record.verify import verify

        take_control(app, page)
        page.get_by_role("button", name="Record").click()
        wait_until(lambda: app.loop.latest().recording != "", what="recording")
        mode = field(page, "Mode")
        mode.click()
        page.get_by_role("option", name="Base orientation").click()
        wait_until(lambda: app.loop.latest().mode == "base_orientation", what="orientation mode")
        field(page, "Target yaw (deg)").fill("-20")
        wait_until(lambda: abs(np.degrees(app.loop.latest().goal_rpy[2]) + 20.0) < 1e-9, what="the goal")
        if app.loop.latest().run_state != "running":
            page.get_by_role("button", name="Start").click()
        t0 = app.loop.latest().t
        wait_until(lambda: app.loop.latest().t > t0 + 2.0, what="two seconds recorded")
        with page.expect_download(timeout=UI_TIMEOUT_MS) as download:
            page.get_by_role("button", name="Stop recording").click()
        path = ARTIFACTS / "ui_session.mcap"
        download.value.save_as(path)
        rec = read_recording(path)
        assert rec.complete and len(rec.steps) >= 200 and rec.metadata["kind"] == "session"
        names = [c["name"] for c in rec.commands]
        assert "SetOrientationTarget" in names
        result = verify(rec)
        assert result.identical, result.describe()

    def test_dynamic_simulation_and_rendered_camera_chosen_from_the_page(self, app, page):
        take_control(app, page)
        page.get_by_role("button", name="Stop").click()
        wait_until(lambda: app.loop.latest().run_state == "paused", what="at rest")
        for label, option, attribute, value in (("Simulation", "Dynamic", "sim", "dynamic"),
                                                ("Features", "Rendered", "feature_source", "rendered")):
            field(page, label).click()
            page.get_by_role("option", name=option).click()
            wait_until(lambda a=attribute, v=value: getattr(app.loop.latest(), a) == v, what=option)
        wait_status(page, "Camera", lambda v: v == "all 4 markers found")
        field(page, "Target yaw (deg)").fill("10")
        wait_until(lambda: abs(np.degrees(app.loop.latest().goal_rpy[2]) - 10.0) < 1e-9, what="the goal")
        t_start = app.loop.latest().t
        page.get_by_role("button", name="Start").click()
        # A failed step pauses, and says why: the simulated time then stops short of this (and the timeout shows it).
        s = app.loop.wait_for(lambda s: s.t > t_start + 1.0, timeout=UI_TIMEOUT_S)
        assert s.run_state == "running", s.message
        wait_status(page, "Orientation error (deg)", lambda v: float(v) < 1.0)
        gap = wait_status(page, "Dynamic vs prediction (deg)", lambda v: v != "-")
        assert 0.0 <= float(gap) < 0.05
        s = app.loop.latest()
        assert s.sim == "dynamic" and s.q_pred is not None and s.camera_frame > 0
        page.screenshot(path=str(ARTIFACTS / "07_dynamic_rendered.png"))


def wait_drag_applied(app, layer, moved, what: str):
    """The snapshot once a drag's goal has reached the loop (`moved`), the drag has ended on the server and its
    last update is applied."""
    wait_until(moved, what=what)
    wait_until(lambda: not layer.dragging, what="the drag's end reaching the server")
    return wait_until(lambda: feature_goal_applied(app), what="the drag's last update applied")


def wait_unchanged(read, window_s: float, what: str, timeout: float = UI_TIMEOUT_S):
    """The value of `read()` once it has kept it for `window_s`: a claim that nothing moves needs a window."""
    deadline = time.monotonic() + timeout
    value, since = read(), time.monotonic()
    while time.monotonic() < deadline:
        time.sleep(0.02)
        now = read()
        if now != value:
            value, since = now, time.monotonic()
        elif time.monotonic() - since >= window_s:
            return value
    raise AssertionError(f"{what}: still changing after {timeout} s (last {value!r})")


def test_replay_a_recording_in_the_browser(new_context, tmp_path):
    from app.cli import main
    from app.record.mcap_file import read_recording
    from app.ui.replay import ReplayApp

    path = tmp_path / "pitch.mcap"
    assert main(["run", "scenarios/g1_pitch_90.toml", "--out", str(tmp_path / "o"), "--quiet", "--set",
                 "duration_s=12", "--record", str(path)]) == 0
    rec = read_recording(path)
    replay = ReplayApp(rec, port=free_port())
    try:
        pg = new_context().new_page()
        pg.goto(replay.url)
        pg.get_by_role("button", name="Play").wait_for()
        assert status(pg, "Recorded time (s)") == f"{rec.steps[0].t:.2f}"
        pg.get_by_role("button", name="Play").click()
        wait_until(lambda: replay.shown_index > 50, what="playing")
        pg.get_by_role("button", name="Pause").click()
        # Playing, the cursor follows the wall clock (50 steps in half a second): paused, it stays, short of the end.
        k = wait_unchanged(lambda: replay.shown_index, 0.5, "paused")
        assert 50 < k < len(rec.steps) - 1, f"paused at step {k} of {len(rec.steps)}"
        slider_row = pg.locator("div.mantine-Flex-root", has=pg.locator("label", has_text=re.compile(r"^Time \(s\)$")))
        slider_row.locator("input").last.fill("10")
        pg.keyboard.press("Enter")
        target = replay.index_at(10.0)
        wait_until(lambda: replay.shown_index == target, what="seeking to 10 s")
        step = rec.steps[target]
        wait_status(pg, "Recorded time (s)", lambda v: v == f"{step.t:.2f}")
        assert status(pg, "Orientation error (deg)") == f"{np.degrees(step.orientation_error):.3f}"
        pg.screenshot(path=str(ARTIFACTS / "05_replay.png"))
    finally:
        replay.close()


# The player's time field (the first input of its playback bar), NaN before it shows.
PLAYBACK_TIME = "parseFloat((document.querySelector('input') || {value: 'NaN'}).value)"


def test_the_exported_html_replay_plays_offline(new_context, tmp_path):
    import functools
    import http.server
    import socketserver
    import threading

    from app.cli import main

    path = tmp_path / "yaw.mcap"
    assert main(["run", "scenarios/g1_yaw_90.toml", "--out", str(tmp_path / "o"), "--quiet", "--set",
                 "duration_s=3", "--record", str(path)]) == 0
    out = tmp_path / "export"
    assert main(["export", str(path), "--out", str(out), "--html", "--html-rate", "10"]) == 0
    replay = out / "replay"
    assert (replay / "recording.viser").stat().st_size > 10_000 and (replay / "index.html").exists()
    alone = tmp_path / "elsewhere" / "replay.html"
    alone.parent.mkdir()
    (replay / "replay.html").rename(alone)

    context = new_context()
    pg = context.new_page()
    errors: list[str] = []
    fetched: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.on("request", lambda r: fetched.append(r.url) if not r.url.startswith("data:") else None)
    pg.goto(alone.as_uri())
    # Polled inside the page: a probe per round trip from here costs what the page's rendering leaves of the CPU.
    pg.wait_for_function(f"() => {PLAYBACK_TIME} > 0.5", timeout=UI_TIMEOUT_MS, polling=200)
    t1 = pg.evaluate(f"() => {PLAYBACK_TIME}")
    pg.wait_for_function(f"() => {PLAYBACK_TIME} != {t1}", timeout=UI_TIMEOUT_MS, polling=100)
    assert errors == [], errors
    assert [u.split("?")[0] for u in fetched] == [alone.as_uri()], f"the page fetched {fetched}"
    pg.screenshot(path=str(ARTIFACTS / "06_html_replay.png"))
    context.close()

    requested: list[str] = []

    class Handler(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args):
            requested.append(self.path)

    with socketserver.TCPServer(("127.0.0.1", 0), functools.partial(Handler, directory=str(replay))) as httpd:
        serving = threading.Thread(target=httpd.serve_forever, name="html-replay-server", daemon=True)
        serving.start()
        try:
            pg = new_context().new_page()
            external: list[str] = []
            pg.on("pageerror", lambda e: errors.append(str(e)))
            pg.on("request", lambda r: external.append(r.url) if not r.url.startswith(("http://127.0.0.1", "data:"))
                  else None)
            pg.goto(f"http://127.0.0.1:{httpd.server_address[1]}/?playbackPath=recording.viser")
            wait_until(lambda: any("recording.viser" in p for p in requested), what="the player's fetch")
            pg.wait_for_function(f"() => {PLAYBACK_TIME} > 0.5", timeout=UI_TIMEOUT_MS, polling=200)
            assert errors == [] and external == [], (errors, external)
            pg.context.close()
        finally:
            httpd.shutdown()
            serving.join(UI_TIMEOUT_S)

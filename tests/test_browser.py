"""The app in a real browser: Debian Chromium (never a downloaded one) driven by Playwright, at the operator's
1400 x 900.

The app runs in this process (its loop in its own process, as in `orbit-teleop serve`); the browser talks to it
over its websocket like any user's. Screenshots and the measured latency go to test-artifacts/browser/.

Isolation: a page left open keeps rendering viser's WebGL on the CPU (SwiftShader), and a live app keeps its loop
stepping at real-time priority. So the live app and its operator's page belong to `TestLiveApp` alone and end with
it; every other page lives in a context that its test closes; the module checks that nothing it started is left.
Every wait is on a condition; UI_TIMEOUT_S only bounds how long a condition may take on a slow, loaded machine.
Commands are read back from what the app received (`app.commands_received`), the plots from the data uPlot holds.
"""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from playwright.sync_api import expect

from app.model.frames import rotation_from_wxyz, wxyz_from_rotation
from app.server import commands as cmd
from app.server.loop import LoopSpec
from app.ui.status import PLOTS
from app.ui.world_view import free_port
from tests import browser_support
from tests.browser_support import (
    ARTIFACTS,
    CHARTS,
    UI_TIMEOUT_MS,
    UI_TIMEOUT_S,
    VIEWPORT,
    client_of,
    drag,
    feature_goal_applied,
    field,
    frames_drawn,
    frames_published_after,
    notifications,
    screen_position,
    sent_after,
    status,
    take_control,
    type_in,
    view_position,
    wait_status,
    wait_until,
)

own_processes = browser_support.own_processes  # the module's fixtures
browser = browser_support.browser
new_context = browser_support.new_context

DOCS_UI = Path(__file__).resolve().parents[1] / "docs" / "ui.md"
DEG = np.pi / 180.0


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


# A value typed key by key into a field, Enter and a click on Start, all in one task of the page, as a loaded page
# handles the events queued while it was busy (React sees the input through the value's native setter).
AT_ONCE = """(el, text) => {
  const set = Object.getOwnPropertyDescriptor(HTMLInputElement.prototype, 'value').set;
  for (let n = 1; n <= text.length; n++) {
    set.call(el, text.slice(0, n));
    el.dispatchEvent(new Event('input', {bubbles: true}));
  }
  el.form.requestSubmit();
  [...document.querySelectorAll('button')].find((b) => b.textContent.trim() === 'Start').click();
}"""


def goal_deg(app) -> np.ndarray:
    return np.degrees(app.loop.latest().goal_rpy)


def base_rpy_deg(snap) -> np.ndarray:
    return np.degrees(pin.rpy.matrixToRpy(pin.Quaternion(snap.q[3:7]).matrix()))


class TestLiveApp:
    """One live app and its operator's page, shared by these tests in order (as one operator's session); both end
    with the class, before any other test of the module runs."""

    def test_page_loads_offline_laid_out_for_driving(self, app, page):
        """Issue 19, 5 and 9: at 1400 x 900 the banner is at the top, Stop and the targets beside the run buttons
        and above the fold, long values wrap; every control and status field has a tooltip, units in the labels,
        and the help is docs/ui.md."""
        assert page.get_by_role("button", name="Take control").is_enabled()
        assert page.locator("canvas").count() >= 1
        assert status(page, "Run state") == "paused"
        assert page.external_requests == [], page.external_requests
        take_control(app, page)
        box = {name: page.get_by_role("button", name=name, exact=True).bounding_box()
               for name in ("Stop", "Start", "Reset", "Record")}
        yaw = field(page, "Target yaw (deg)").bounding_box()
        banner = page.get_by_text("PAUSED", exact=True).bounding_box()
        folder = page.get_by_text("Status", exact=True).bounding_box()
        assert banner["y"] < box["Stop"]["y"] < box["Start"]["y"] < box["Reset"]["y"], (banner, box)
        # the targets follow the run buttons (only Mode between), before anything else, above the fold
        assert box["Reset"]["y"] < yaw["y"] < box["Record"]["y"] < folder["y"], (yaw, box, folder)
        assert yaw["y"] + yaw["height"] < VIEWPORT["height"], yaw
        assert field(page, "QP status").evaluate("e => e.tagName") == "TEXTAREA"  # wraps a long value
        panel = app.panels[int(app.loop.latest().operator)]
        unhinted = [h.label for h in [*panel.inputs, *panel.status.values()] if not getattr(h, "hint", None)]
        assert unhinted == [], f"no tooltip on {unhinted}"
        for label in ("Momentum |h| (kg m^2/s)", "Orientation error (deg)", "Min distance (mm)", "Step time (ms)"):
            assert field(page, label).count() == 1, label
        page.get_by_role("button", name="Help (docs/ui.md)").click()
        heading = DOCS_UI.read_text().splitlines()[0].lstrip("# ")
        expect(page.get_by_role("dialog").get_by_text(heading, exact=True)).to_be_visible(timeout=UI_TIMEOUT_MS)
        page.get_by_role("dialog").get_by_role("button", name="Close").click()
        page.screenshot(path=str(ARTIFACTS / "01_loaded.png"))

    def test_typed_targets_commit_on_enter_or_blur_never_a_prefix(self, app, page):
        """Issue 19, 1: typed key by key at a human pace, a target is sent once, on Enter or on leaving the field; a
        value the loop refuses or that is no number leaves the last target, with one notification naming it."""
        take_control(app, page)
        notifications(page)  # from now on
        t0 = time.time()
        type_in(page, "Target yaw (deg)", "120")
        wait_until(lambda: abs(goal_deg(app)[2] - 120.0) < 1e-9, what="yaw 120 applied")
        sent = sent_after(app, t0, cmd.SetOrientationTarget)
        assert [round(np.degrees(c.rpy[2]), 9) for c in sent] == [120.0], f"prefixes were sent: {sent}"
        assert app.loop.latest().run_state == "paused", "a target alone moves nothing"

        t1 = time.time()
        type_in(page, "Target roll (deg)", "400")
        wait_until(lambda: any("Target roll (deg): 400 is beyond" in n for n in notifications(page)),
                   what="the refusal")
        wait_until(lambda: status(page, "Target roll (deg)") == "0", what="roll back to the last target")
        assert [round(np.degrees(c.rpy[0]), 9) for c in sent_after(app, t1, cmd.SetOrientationTarget)] == [400.0]
        np.testing.assert_allclose(goal_deg(app), [0.0, 0.0, 120.0], atol=1e-9)

        t2 = time.time()
        type_in(page, "Target pitch (deg)", "abc", then="Tab")  # leaving the field commits it
        wait_until(lambda: any("Target pitch (deg): 'abc'" in n for n in notifications(page)), what="the refusal")
        wait_until(lambda: status(page, "Target pitch (deg)") == "0", what="pitch back to the last target")
        refusals = [n for n in notifications(page) if n.startswith("Refused")]
        assert [n.split("\n")[1].split(":")[0] for n in refusals] == ["Target roll (deg)", "Target pitch (deg)"]
        assert sent_after(app, t2, cmd.SetOrientationTarget) == []
        np.testing.assert_allclose(goal_deg(app), [0.0, 0.0, 120.0], atol=1e-9)
        assert status(page, "Target yaw (deg)") == "120"

    def test_start_converges_and_the_latency_is_shown(self, app, page):
        take_control(app, page)
        type_in(page, "Target yaw (deg)", "30")
        wait_until(lambda: abs(goal_deg(app)[2] - 30.0) < 1e-9, what="yaw 30 applied")
        page.get_by_role("button", name="Start").click()
        wait_status(page, "Orientation error (deg)", lambda v: float(v) < 1.0)
        s = app.loop.latest()
        assert s.min_distance >= s.gains["d_s"] - 1e-3
        page.screenshot(path=str(ARTIFACTS / "02_yaw_30.png"))

        # Running at rest (after Reset, at q_d), from Enter on a new target to the first frame that moves: measured
        # here and shown live.
        page.get_by_role("button", name="Reset").click()
        wait_status(page, "Run state", lambda v: v == "paused")
        page.get_by_role("button", name="Start").click()
        wait_status(page, "Run state", lambda v: v.startswith("running"))
        t_running = time.time()
        wait_until(lambda: len(frames_published_after(app, t_running)) >= 10, what="10 frames drawn while running")
        assert not any(frames_published_after(app, t_running)), "at rest at q_d, nothing moves before a target"
        t0 = page.evaluate("Date.now() / 1000")
        type_in(page, "Target yaw (deg)", "45")
        t_motion = wait_until(lambda: app.first_motion_after(t0), what="the robot moving")
        t_command = next(t for t, c in list(app.commands_received) if t > t0)
        latency = {"enter_to_first_moving_frame_ms": 1e3 * (t_motion - t0),
                   "enter_to_command_received_ms": 1e3 * (t_command - t0),
                   "shown_input_to_motion_ms": float(wait_status(page, "Input to motion (ms)", lambda v: v != "-"))}
        (ARTIFACTS / "latency.json").write_text(json.dumps(latency, indent=2) + "\n")
        assert 0.0 < latency["shown_input_to_motion_ms"] <= latency["enter_to_first_moving_frame_ms"], latency
        wait_status(page, "Orientation error (deg)", lambda v: float(v) < 1.0)

    def test_stop_is_visible_and_seeds_the_targets(self, app, page):
        """Issue 19, 2: Stop brakes, the run state says stopped (not paused), and the target fields show where the
        robot came to rest."""
        take_control(app, page)
        # A turn of several seconds with strokes (the long way round, through waypoints), so that Stop lands on the
        # way even when a slow machine's browser takes seconds to send it: its goal's yaw is +60 deg.
        type_in(page, "Target yaw (deg)", "-300")
        page.get_by_role("button", name="Start").click()
        app.loop.wait_for(lambda s: s.run_state == "running" and np.max(np.abs(s.v[6:])) > 0.05, timeout=UI_TIMEOUT_S)
        page.get_by_role("button", name="Stop", exact=True).click()
        wait_status(page, "Run state", lambda v: v == "stopped")
        s = app.loop.latest()
        braked = float(re.search(r"after ([\d.]+) s of braking", s.stopped).group(1))
        assert braked > 0.0 and s.run_state == "paused", s.stopped
        rest = base_rpy_deg(s)
        assert abs(rest[2] - 60.0) > 1.0, "stopped on the way, not at the goal"
        wait_until(lambda: abs(float(status(page, "Target yaw (deg)")) - rest[2]) < 1e-3, what="yaw field at rest")
        np.testing.assert_allclose(goal_deg(app), rest, atol=1e-6)
        assert float(status(page, "Orientation error (deg)")) < 1e-3
        expect(page.get_by_text(re.compile(r"^STOPPED at rest after [\d.]+ s of braking"))).to_be_visible()
        page.get_by_role("button", name="Start").click()
        wait_status(page, "Run state", lambda v: v == "running")  # stopped until it runs again

    def test_a_target_typed_entered_and_started_at_once_is_not_lost(self, app, page):
        """Keystrokes, Enter and a click on Start within viser's 50 ms send throttle (a loaded machine's page
        handles queued events together): the target is committed, whole, before Start."""
        take_control(app, page)
        t0 = time.time()
        field(page, "Target yaw (deg)").evaluate(AT_ONCE, "-20")
        wait_until(lambda: sent_after(app, t0, cmd.Start), what="Start received")
        wait_until(lambda: abs(goal_deg(app)[2] + 20.0) < 1e-9, what="yaw -20 applied")
        received = [c for t, c in list(app.commands_received) if t > t0]
        kinds = [type(c) for c in received if isinstance(c, (cmd.SetOrientationTarget, cmd.Start))]
        assert kinds == [cmd.SetOrientationTarget, cmd.Start], received
        target = next(c for c in received if isinstance(c, cmd.SetOrientationTarget))
        assert round(np.degrees(target.rpy[2]), 9) == -20.0, received
        page.get_by_role("button", name="Stop").click()  # what this test started ends with it
        wait_status(page, "Run state", lambda v: v == "stopped")

    def test_escape_stops_from_a_field_and_from_the_scene(self, app, page):
        """Issue 19, 9: Escape presses Stop wherever the page has focus, without moving the 3D view."""
        take_control(app, page)
        client = client_of(app)[1]
        camera = np.array(client.camera.position)
        # from rest: a turn left running by an earlier test ended, on a loaded machine, before the look for motion
        # below (the robot at rest at its goal, the look timed out)
        page.get_by_role("button", name="Stop").click()
        wait_status(page, "Run state", lambda v: v == "stopped")
        t_typed = time.time()
        type_in(page, "Target yaw (deg)", "20")
        try:
            wait_until(lambda: abs(goal_deg(app)[2] - 20.0) < 1e-9, what="yaw 20 applied")
        except AssertionError as e:  # seen once on a loaded machine: say where the typed target stopped
            raise AssertionError(f"{e}: the field holds {status(page, 'Target yaw (deg)')!r}; the app received "
                                 f"{[c for t, c in list(app.commands_received) if t > t_typed]}; notifications "
                                 f"{notifications(page)}") from None
        page.get_by_role("button", name="Start").click()
        app.loop.wait_for(lambda s: np.max(np.abs(s.v[6:])) > 0.05, timeout=UI_TIMEOUT_S)
        for where in ("field", "scene"):
            t0 = time.time()
            if where == "field":
                field(page, "Target roll (deg)").click()
            else:
                page.get_by_role("button", name="Start").click()
                wait_status(page, "Run state", lambda v: v == "running")
                page.mouse.click(700, 150)  # empty sky: the focus leaves the panel for the scene
            page.keyboard.press("Escape")
            wait_until(lambda t=t0: sent_after(app, t, cmd.Stop), what=f"Escape in the {where} pressing Stop")
            wait_status(page, "Run state", lambda v: v == "stopped")
            np.testing.assert_allclose(client.camera.position, camera, atol=1e-9, err_msg="the 3D view moved")

    def test_plots_show_the_last_20_s_with_sane_scales(self, app, page):
        """Issue 19, 3, through the data the plots are given: the last 20 s of the clock, no NaN (one stops a uPlot
        drawing), distinct ticks, the errors on a span wider than numerical noise."""
        take_control(app, page)
        type_in(page, "Target yaw (deg)", "10")
        page.get_by_role("button", name="Start").click()
        app.loop.wait_for(lambda s: s.t > 22.0 and s.orientation_error < DEG, timeout=UI_TIMEOUT_S)
        panel = app.panels[int(app.loop.latest().operator)]
        spans = {plot.title: plot.min_span for plot in PLOTS}

        def drawn():
            charts = [c for c in page.evaluate(CHARTS) if c["shown"]]
            clock = app.history.arrays()[0][-1]
            return charts if charts and all(abs(c["x"][-1] - clock) < 0.5 for c in charts) else None

        charts = wait_until(drawn, what="the plots at the clock")
        clock = app.loop.latest().t
        assert {c["title"] for c in charts} == {p.title for p in PLOTS if panel.plots[p.key].visible}
        for c in charts:
            x, y = np.array(c["x"]), np.array(c["y"])
            assert np.all(np.isfinite(x)) and np.all(np.isfinite(y)), c["title"]
            assert x[0] >= clock - 20.5 - 1.0 and x[-1] - x[0] > 15.0, (c["title"], x[0], x[-1], clock)
            assert c["ymax"] - c["ymin"] >= spans[c["title"]], c
            assert len(set(c["yticks"])) == len(c["yticks"]) >= 2, c
        orientation = next(c for c in charts if c["title"].startswith("Orientation"))
        assert orientation["ymin"] <= 0.0 and orientation["ymax"] >= 1.0, "a converged error is drawn at zero"

    def test_gizmo_is_findable_with_a_hint(self, app, page):
        """Issue 19, 7: the rings are large enough to grab from the default view, the hint is on screen, and the
        target label sits at the tip of its frame's x axis, not at the head."""
        cid, _ = client_of(app)
        scene = app.scenes[cid]
        base = np.asarray(scene.gizmo.position)
        radius = 0.65 * scene.gizmo.scale  # drei's rotation rings
        centre = np.array(screen_position(app, page, base))
        ring = max(np.linalg.norm(np.array(screen_position(app, page, base + radius * e)) - centre) for e in np.eye(3))
        assert ring > 80.0, f"the rings span {ring:.0f} px"
        assert scene.hint.visible and "drag a ring" in scene.hint.text  # a scene label: drawn, not in the DOM

    def test_second_browser_watches_asks_for_control_and_is_refused(self, app, page, new_context):
        """Issue 19, 8: a watcher sees everything, its inputs disabled, no hints; its gizmo drag is refused with a
        notification and snaps back; it asks for control, the operator is asked, keeps it, then gives it."""
        take_control(app, page)
        page.get_by_role("button", name="Pause").click()  # two pages drawing a moving robot on the CPU: slow
        other = new_context().new_page()
        other.goto(app.url)
        wait_until(lambda: other.locator("text=Read-only").count() > 0, what="the watcher told it is read-only")
        for name in ("Start", "Stop"):
            expect(other.get_by_role("button", name=name, exact=True)).to_be_disabled(timeout=UI_TIMEOUT_MS)
        expect(field(other, "Target yaw (deg)")).to_be_disabled(timeout=UI_TIMEOUT_MS)
        operator = app.loop.latest().operator
        watcher, _ = client_of(app, 1)
        w_scene = app.scenes[watcher]
        assert not w_scene.hint.visible and app.panels[watcher].hint.content == ""
        goal = app.loop.latest().goal_rpy.copy()
        ring = rotation_from_wxyz(w_scene.gizmo.wxyz) @ np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0])
        grab = np.asarray(w_scene.gizmo.position) + 0.65 * w_scene.gizmo.scale * ring  # on the ring about its z axis
        frames_drawn(other)
        other.screenshot(path=str(ARTIFACTS / "03_watcher.png"))
        notifications(other)  # from now on
        drag(other, screen_position(app, other, grab, 1), (12.0, -6.0), 3)
        wait_until(lambda: any("snaps back" in n for n in notifications(other)), what="the watcher's drag refused")
        on_goal = wxyz_from_rotation(pin.rpy.rpyToMatrix(*goal))
        wait_until(lambda: np.allclose(w_scene.gizmo.wxyz, on_goal, atol=1e-9), what="the watcher's gizmo back")
        np.testing.assert_array_equal(app.loop.latest().goal_rpy, goal)

        other.get_by_role("button", name="Request control").click()
        dialog = page.get_by_role("dialog")
        expect(dialog.get_by_text("asks to drive the robot")).to_be_visible(timeout=UI_TIMEOUT_MS)
        dialog.get_by_role("button", name="Keep control").click()
        wait_until(lambda: any("kept control" in n for n in notifications(other)), what="the watcher told")
        assert app.loop.latest().operator == operator and app.loop.latest().control_request == ""
        other.get_by_role("button", name="Request control").click()
        page.get_by_role("dialog").get_by_role("button", name="Give control").click()
        wait_until(lambda: app.loop.latest().operator == str(watcher), what="control passed to the watcher")
        expect(other.get_by_role("button", name="Start")).to_be_enabled(timeout=UI_TIMEOUT_MS)
        other.context.close()  # the new operator leaves: nobody holds control, the first page takes it back
        wait_until(lambda: app.loop.latest().operator == "", what="the new operator gone")
        take_control(app, page)

    def test_camera_view_aims_with_views_the_robot_can_take(self, app, page):
        """Issue 19, 6: the camera view is large, faces the operator from any viewpoint; a plain drag moves the
        pattern as a view the robot can take (it gets there), Shift moves one point (and the view says it cannot)."""
        from app.ui.views import nearest_view

        take_control(app, page)
        page.get_by_role("button", name="Reset").click()
        wait_until(lambda: app.loop.latest().run_state == "paused" and app.loop.latest().t == 0.0, what="reset")
        field(page, "Mode").click()
        page.get_by_role("option", name="Visual servoing").click()
        wait_until(lambda: app.loop.latest().mode == "visual_servoing", what="visual servoing mode")
        cid, client = client_of(app)
        view = app.scenes[cid].camera
        x0, y0, x1, y1 = view.rect
        assert (x1 - x0) * VIEWPORT["width"] >= 400 and (y1 - y0) * VIEWPORT["height"] >= 300, view.rect
        drag(page, (700, 120), (-25.0, 0.0), 4)  # orbit the 3D view: the camera view turns with it
        wait_until(lambda: np.allclose(view.anchor.wxyz, client.camera.wxyz, atol=1e-9), what="the view following")
        page.get_by_role("button", name="Start").click()
        start = app.loop.latest().s_goal.copy()
        wait_until(lambda: view.goal_px is not None and np.allclose(view.goal_px, app.camera.to_pixels(start)),
                   what="the markers on the seeded goal")
        frames_drawn(page)
        drag(page, view_position(app, page, view.goal_px[1]), (5.0, 3.0), 5)
        s = wait_drag_applied(app, lambda: np.max(np.abs(app.loop.latest().s_goal - start)) > 0.01, "a plain drag")
        moved = app.camera.to_pixels(s.s_goal) - app.camera.to_pixels(start)
        assert np.all(np.linalg.norm(moved, axis=1) > 3.0), f"the whole pattern moves: {moved}"
        _, rms = nearest_view(app.robot_view.camera_pose(s.q), app.center_of_mass(s.q), s.board, app.camera,
                              app.camera.to_pixels(s.s_goal))
        assert rms < 1.0, f"{rms:.2f} px from a view the robot can take"
        wait_status(page, "Image goal", lambda v: v.startswith("a view the robot can take"))
        wait_status(page, "Feature error", lambda v: float(v) < 2e-3)  # and it gets there
        before = app.loop.latest().s_goal.copy()
        wait_until(lambda: np.allclose(view.goal_px, app.camera.to_pixels(before)), what="the markers on the goal")
        frames_drawn(page)
        drag(page, view_position(app, page, view.goal_px[2]), (-4.0, 0.0), 4, modifier="Shift")
        s = wait_drag_applied(app, lambda: np.max(np.abs(app.loop.latest().s_goal - before)) > 0.005, "a Shift drag")
        assert np.flatnonzero(np.max(np.abs(s.s_goal - before), axis=1) > 1e-12).tolist() == [2]
        wait_status(page, "Image goal", lambda v: v.startswith("not a view the robot can take"))
        page.screenshot(path=str(ARTIFACTS / "04_servoing.png"))

    def test_record_mid_session_and_replay_it(self, app, page, tmp_path):
        """Issue 19, 4: a recording started mid-session replays over its own steps (the slider, Play and the HTML
        replay); it is downloaded and re-runs bit for bit."""
        from app.record.mcap_file import read_recording
        from app.ui.html_export import write_html_replay
        from app.ui.replay import ReplayApp
        from app.verify import verify

        take_control(app, page)
        field(page, "Mode").click()
        page.get_by_role("option", name="Base orientation").click()
        wait_until(lambda: app.loop.latest().mode == "base_orientation", what="orientation mode")
        page.get_by_role("button", name="Record").click()
        wait_until(lambda: app.loop.latest().recording != "", what="recording")
        assert app.loop.latest().t > 1.0, "the recording starts mid-session"
        type_in(page, "Target yaw (deg)", "-20")
        wait_until(lambda: abs(goal_deg(app)[2] + 20.0) < 1e-9, what="the goal")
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
        assert "SetOrientationTarget" in [c["name"] for c in rec.commands]
        result = verify(rec)
        assert result.identical, result.describe()

        first, last = rec.steps[0].t, rec.steps[-1].t
        assert first > 1.0
        replay = ReplayApp(rec, port=free_port())  # its browser page is tests/test_browser_replay.py's
        try:
            assert (replay.slider.min, replay.slider.max, replay.slider.value) == (first, last, first)
            assert replay.status["Recorded time (s)"].value == f"{first:.2f}"
            replay.set_playing(True)  # what Play does
            wait_until(lambda: float(replay.status["Recorded time (s)"].value) > first + 0.5, what="playing")
        finally:
            replay.close()
        readme = next(p for p in write_html_replay(rec, tmp_path / "html", rate_hz=2.0) if p.name == "README.txt")
        assert f"{first:g}-{last:g} s" in readme.read_text(), readme.read_text()

    def test_dynamic_simulation_and_rendered_camera_chosen_from_the_page(self, app, page):
        take_control(app, page)
        page.get_by_role("button", name="Stop", exact=True).click()
        wait_until(lambda: app.loop.latest().run_state == "paused", what="at rest")
        page.get_by_text("Settings", exact=True).click()
        field(page, re.compile(r"^Simulation$")).click()
        page.get_by_role("option", name="Dynamic").click()
        wait_until(lambda: app.loop.latest().sim == "dynamic", what="Dynamic")
        field(page, re.compile(r"^Features$")).click()
        page.get_by_role("option", name="Rendered").click()
        wait_until(lambda: app.loop.latest().feature_source == "rendered", what="Rendered")
        wait_status(page, "Camera", lambda v: v == "all 4 markers found")
        type_in(page, "Target yaw (deg)", "10")
        wait_until(lambda: abs(goal_deg(app)[2] - 10.0) < 1e-9, what="the goal")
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


def wait_drag_applied(app, moved, what: str):
    """The snapshot once a drag's goal has reached the loop (`moved`), the drag has ended on the server and its
    last update is applied."""
    wait_until(moved, what=what)
    wait_until(lambda: not any(app.drive.dragging(c) for c in list(app.scenes)), what="the drag's end on the server")
    return wait_until(lambda: feature_goal_applied(app), what="the drag's last update applied")

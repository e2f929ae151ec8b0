"""The browser app's pure parts, without a browser: the views the robot can take and the drags that keep to them,
what the status, the banner and the plots are given, control passing from an idle operator, and the panel's fault
(what the app shows when the loop process dies)."""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin
import pytest

from app.server import commands as cmd
from app.server.session import TeleopSession, default_scenario
from app.ui import status as st
from app.ui.camera_view import ViewGeometry, pattern_edit
from app.ui.views import nearest_view, view_px


@pytest.fixture(scope="module")
def at_rest(g1):
    """A snapshot of the default session at q_d, and the pieces of its camera's view."""
    s = TeleopSession(default_scenario("g1"), robot=g1)
    s.apply(cmd.SetMode("visual_servoing"))
    snap = s.snapshot()
    data = g1.model.createData()
    pin.framesForwardKinematics(g1.model, data, snap.q)
    oMc = data.oMf[g1.camera_frame_id].copy()
    com = pin.centerOfMass(g1.model, data, snap.q).copy()
    return snap, oMc, com


def test_a_plain_drag_is_a_view_the_robot_can_take_and_shift_is_not(g1, at_rest):
    snap, oMc, com = at_rest
    cam = g1.camera
    start = cam.to_pixels(snap.s_goal)
    _, rms = nearest_view(oMc, com, snap.board, cam, start)
    assert rms < 1e-9, "the seeded goal is the view the robot has"
    view = ViewGeometry.nearest(oMc, com, snap.board, cam, start)
    d = np.array([12.0, -7.0])
    aimed = pattern_edit(start, 1, start[1], start[1] + d, None, view)
    np.testing.assert_allclose(aimed[1], start[1] + d, atol=1e-6)  # the grabbed point follows the pointer
    assert np.all(np.linalg.norm(aimed - start, axis=1) > 3.0), "the whole pattern moves"
    assert nearest_view(oMc, com, snap.board, cam, aimed)[1] < 1e-6
    turned = pattern_edit(start, 0, start[0], start[0] + (0.0, 15.0), "cmd/ctrl", view)
    assert nearest_view(oMc, com, snap.board, cam, turned)[1] < 1e-6
    one = pattern_edit(start, 2, start[2], start[2] + d, "shift", view)
    assert np.flatnonzero(np.any(one != start, axis=1)).tolist() == [2]
    assert nearest_view(oMc, com, snap.board, cam, one)[1] > 2.0, "one point alone is no view it can take"
    R = pin.exp3(np.array([0.0, 0.05, 0.02]))
    np.testing.assert_allclose(nearest_view(oMc, com, snap.board, cam, view_px(oMc, com, R, snap.board, cam))[0], R,
                               atol=1e-7)


def test_plot_data_is_finite_and_keeps_a_sensible_span():
    t = np.linspace(0.0, 30.0, 301)
    noise = 3e-14 * (1 + np.sin(t))
    y = np.where(t < 10.0, np.nan, noise)  # not applicable at first (as the feature error outside servoing)
    x, v, bounds = st.plot_data(t, y, st.Plot("e", "error (deg)", 1.0, True))
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(v)) and np.all(np.isfinite(bounds))
    assert x[0] >= t[-1] - st.PLOT_WINDOW_S and x[-1] == t[-1], "the last 20 s of the clock"
    assert bounds.min() == 0.0 and bounds.max() == 1.0, "numerical noise is drawn flat at zero"
    x, v, bounds = st.plot_data(t, np.full_like(t, 0.0938507), st.Plot("d", "distance (mm)", 20.0, False, 1e3))
    assert bounds.max() - bounds.min() == pytest.approx(20.0) and bounds.min() < 93.85 < bounds.max()
    assert st.plot_data(t, np.full_like(t, np.nan), st.Plot("e", "error (deg)", 1.0, True)) is None


def test_status_has_units_and_the_banner_says_what_matters(at_rest):
    snap, _, _ = at_rest
    values = st.status_values(snap, "a view the robot can take", 42.4)
    assert set(values) == {name for name, _ in st.STATUS_FIELDS}
    assert values["Input to motion (ms)"] == "42" and values["Feature error (normalized)"] != "-"
    assert all(hint for _, hint in st.STATUS_FIELDS)
    import dataclasses

    stopped = dataclasses.replace(snap, stopped="stopped: at rest after 0.06 s of braking",
                                  stalled="stalled at joint limits: left_knee", recording="/tmp/x/session-1.mcap")
    assert st.banner_parts(stopped) == ["STOPPED at rest after 0.06 s of braking",
                                        "stalled at joint limits: left_knee", "REC session-1.mcap"]
    failed = dataclasses.replace(snap, recording="", recording_error="no space left on device")
    assert st.banner_parts(failed)[-1] == "recording failed: no space left on device"
    assert st.status_values(failed)["Recording"] == "failed: no space left on device"
    assert st.banner_parts(snap, "loop process died: SIGKILL") == ["ROBOT GONE: loop process died: SIGKILL"]


def test_control_passes_from_an_idle_operator_only(at_rest):
    """The app sends GrantControl (as the local process) once the operator has been idle for `control_idle_s`."""
    import dataclasses

    from app.ui.drive import Drive

    class Loop:
        def __init__(self):
            self.sent = []

        def send(self, command, sender=""):
            self.sent.append((command, sender))

    class App:
        loop = Loop()

    drive = Drive(App())
    snap = dataclasses.replace(at_rest[0], operator="1", control_request="2", control_idle_s=30.0)
    drive.sent(cmd.Start(), 1, snap)
    drive.hand_over(snap, "2")
    assert App.loop.sent == [], "the operator was active a moment ago"
    drive.last_input["1"] = time.time() - 31.0
    drive.hand_over(snap, "2")
    (command, sender), = App.loop.sent
    assert isinstance(command, cmd.GrantControl) and command.to == "2" and sender == ""
    assert command.reason.startswith("the operator was idle for 3")


def test_show_fault_says_the_robot_is_gone_and_disables_every_control():
    """What the app calls when the loop process dies: a notification that stays, the banner and the run state say
    so, every control disabled (also after the next sync)."""
    import viser

    from app.model.robot_model import RobotModel
    from app.ui.panel import ClientPanel
    from app.ui.world_view import free_port

    class Client:  # the parts of a viser client a panel uses; the GUI is the server's (no browser needed)
        def __init__(self, gui):
            self.gui, self.notes = gui, []

        def add_notification(self, title, body, **kwargs):
            self.notes.append((title, body, kwargs))

    server = viser.ViserServer(port=free_port(), verbose=False)
    try:
        client = Client(server.gui)
        panel = ClientPanel(client, lambda *a: None, {}, 4, RobotModel.load("g1").camera, lambda *a: None)
        panel.show_fault("The robot's loop stopped", "loop process died: SIGKILL")
        (title, body, kwargs), = client.notes
        assert (title, body) == ("The robot's loop stopped", "loop process died: SIGKILL")
        assert kwargs["auto_close_seconds"] is None
        assert "ROBOT GONE: loop process died: SIGKILL" in panel.banner.content
        assert panel.status["Run state"].value == "gone: loop process died: SIGKILL"
        assert all(h.disabled for h in panel.inputs) and panel.take.disabled and panel.stop_key.disabled
    finally:
        server.stop()

"""The MPC planner from the browser: chosen in Settings, its status live, its plan drawn ahead of the robot
(`Show plan`), in Debian Chromium driven by Playwright, as the other browser tests (tests/browser_support.py)."""

from __future__ import annotations

import re

import numpy as np
import pytest

from app.server import commands as cmd
from app.server.loop import LoopSpec
from app.ui.world_view import free_port
from tests import browser_support
from tests.browser_support import ARTIFACTS, VIEWPORT, field, take_control, type_in, wait_status, wait_until

own_processes = browser_support.own_processes
browser = browser_support.browser


@pytest.fixture(scope="module")
def app():
    from app.ui.app import TeleopApp

    teleop = TeleopApp(LoopSpec(robot="g1"), port=free_port())
    yield teleop
    teleop.close()
    assert not teleop.loop.alive


def test_the_planner_is_chosen_shown_and_drawn_from_the_page(app, browser):
    context = browser.new_context(viewport=VIEWPORT)
    context.set_default_timeout(browser_support.UI_TIMEOUT_MS)
    try:
        page = context.new_page()
        page.goto(app.url)
        take_control(app, page)
        assert browser_support.status(page, "MPC plan") == "-"  # today's strokes
        page.get_by_text("Settings", exact=True).click()
        field(page, re.compile(r"^Planner$")).click()
        page.get_by_role("option", name="MPC (plans ahead)").click()
        wait_until(lambda: app.loop.latest().planner == "mpc", what="the MPC planner chosen")
        wait_status(page, "MPC plan", lambda v: v == "idle")  # its process is up (it says "starting" until then)
        type_in(page, "Target roll (deg)", "120")  # a turn of a few seconds
        wait_until(lambda: abs(np.degrees(app.loop.latest().goal_rpy[0]) - 120.0) < 1e-9, what="the goal")
        page.get_by_role("button", name="Start").click()
        wait_until(lambda: app.loop.latest().plan.state == "tracking", what="a plan tracked")
        app.loop.request(cmd.Pause())  # mid-turn, at once (a click waits on a loaded page): the plan stays in force
        assert app.loop.latest().plan.state == "tracking"
        shown = wait_status(page, "MPC plan", lambda v: v.startswith("tracking"))
        assert re.search(r"solve \d+ ms, \d+ it", shown), shown
        wait_until(lambda: app.plan.shown == 5, what="the plan drawn ahead of the robot")
        page.screenshot(path=str(ARTIFACTS / "08_mpc_plan.png"))
        page.get_by_label("Show plan").uncheck()
        wait_until(lambda: not app.plan.visible and app.plan.shown == 0, what="the plan hidden")
        page.get_by_role("button", name="Start").click()
        wait_status(page, "Orientation error (deg)", lambda v: float(v) < 1.0)
        wait_status(page, "MPC plan", lambda v: v.startswith("finishing"))
    finally:
        context.close()

"""Fixtures and helpers of the browser tests (tests/test_browser*.py): the browser and its pages, finding viser's
inputs in the page, waiting on conditions, reading notifications and plots, and where a world point or a
camera-view pixel is on the screen. A test module imports the fixtures it uses (`own_processes`, which is
autouse, `browser`, `new_context`): each module starts one browser and checks that nothing it started is left."""

from __future__ import annotations

import os
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from app.model.frames import rotation_from_wxyz
from app.server import commands as cmd
from app.tools.browser import NoBrowser, chromium_path, chromium_profiles, launch, processes_marked

ARTIFACTS = Path(__file__).resolve().parents[1] / "test-artifacts" / "browser"
MARKER = "ORBIT_BROWSER_TESTS"  # in the environment of every process a browser test module starts
# Started once per interpreter by multiprocessing's shared memory, idle, and meant to outlive any one module.
RESIDENT = ("multiprocessing.resource_tracker",)

UI_TIMEOUT_S = 120.0
UI_TIMEOUT_MS = UI_TIMEOUT_S * 1e3
VIEWPORT = {"width": 1400, "height": 900}  # the operator's window of issue 19
HUMAN_KEY_DELAY_MS = 150  # typing at a human pace

# Each uPlot chart of the page as uPlot holds it (viser's test point): the data it was given, its scales and ticks.
CHARTS = """() => Object.values((window.__viserTestpoints || {}).uplots || {}).map(v => {
  const c = v.chart; const title = c.root.querySelector('.u-title');
  return {title: title ? title.textContent : '', x: Array.from(c.data[0]), y: Array.from(c.data[1]),
          ymin: c.scales.y.min, ymax: c.scales.y.max, yticks: c.axes[1]._values || [],
          shown: c.root.offsetParent !== null};
})"""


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
        pytest.fail(f"left running after the module: {left()}", pytrace=False)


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


def field(page, label: str):
    """viser labels are not linked to their inputs: find the row by its label, then its input (or text area)."""
    return page.locator("div.mantine-Flex-root", has=page.locator("label", has_text=label)).locator(
        "input, textarea").first


def status(page, label: str) -> str:
    return field(page, label).input_value()


@contextmanager
def replay_page(new_context, rec):
    """A `ReplayApp` of `rec` and a page on it, loaded: (replay, page); the replay closed after."""
    from app.ui.replay import ReplayApp
    from app.ui.world_view import free_port

    replay = ReplayApp(rec, port=free_port())
    try:
        page = new_context().new_page()
        page.goto(replay.url)
        page.get_by_role("button", name="Play").wait_for()
        yield replay, page
    finally:
        replay.close()


def wait_until(predicate, timeout: float = UI_TIMEOUT_S, what: str = "condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.02)
    raise AssertionError(f"{what} not met within {timeout} s")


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


def frames_drawn(page, n: int = 3) -> None:
    """Waits for the page to draw `n` more frames: what the server sent before is on screen, however slow the page."""
    page.evaluate("n => new Promise(done => { const tick = k => k ? requestAnimationFrame(() => tick(k - 1)) "
                  ": done(); tick(n); })", n)


def frames_published_after(app, t_wall: float) -> list[bool]:
    """Whether the robot moved, for each frame the publisher drew after `t_wall`."""
    return [moved for t, moved in list(app.published) if t > t_wall]


_SEEN = """() => {
  if (!window.__notes) {
    window.__notes = [];
    const look = () => document.querySelectorAll('.mantine-Notification-root').forEach((n) => {
      if (!n.__seen) { n.__seen = true; window.__notes.push(n.innerText); } });
    new MutationObserver(look).observe(document.body, {childList: true, subtree: true});
    look();
  }
  return window.__notes;
}"""


def notifications(page) -> list[str]:
    """Every notification the page has shown since first asked (they close by themselves after a few seconds,
    which on a page drawing one frame a second can be before a test looks)."""
    return page.evaluate(_SEEN)


def sent_after(app, t_wall: float, kind) -> list:
    """The commands of type `kind` the app received from browsers after `t_wall` (what the loop was sent)."""
    return [c for t, c in list(app.commands_received) if t > t_wall and isinstance(c, kind)]


def client_of(app, page_index: int = 0):
    """(client id, viser client) of the `page_index`-th browser that connected."""
    return sorted(app.server.get_clients().items())[page_index]


def screen_position(app, page, p_world: np.ndarray, page_index: int = 0) -> tuple[float, float]:
    """Where a world point appears in the page, through that client's viser camera (OpenCV axes)."""
    cam = client_of(app, page_index)[1].camera
    p_c = rotation_from_wxyz(cam.wxyz).T @ (np.asarray(p_world) - np.asarray(cam.position))
    box = page.locator("canvas").first.bounding_box()
    f = 0.5 * box["height"] / np.tan(0.5 * cam.fov)
    return box["x"] + 0.5 * box["width"] + f * p_c[0] / p_c[2], box["y"] + 0.5 * box["height"] + f * p_c[1] / p_c[2]


def view_position(app, page, uv: np.ndarray, page_index: int = 0) -> tuple[float, float]:
    """Where pixel `uv` of the head camera's image is in the page: its camera view's rectangle on the canvas."""
    view = app.scenes[client_of(app, page_index)[0]].camera
    x0, y0, x1, y1 = view.rect
    box = page.locator("canvas").first.bounding_box()
    return (box["x"] + (x0 + uv[0] / app.camera.width_px * (x1 - x0)) * box["width"],
            box["y"] + (y0 + uv[1] / app.camera.height_px * (y1 - y0)) * box["height"])


def drag(page, start: tuple[float, float], step: tuple[float, float], n: int, modifier: str | None = None) -> None:
    """A mouse drag in `n` steps, one drawn frame each (a software-rendering page reads a few a second)."""
    if modifier:
        page.keyboard.down(modifier)
    page.mouse.move(*start)
    page.mouse.down()
    for k in range(1, n + 1):
        page.mouse.move(start[0] + step[0] * k, start[1] + step[1] * k)
        frames_drawn(page, 2)
    page.mouse.up()
    if modifier:
        page.keyboard.up(modifier)


def take_control(app, page) -> None:
    from playwright.sync_api import expect

    if app.loop.latest().operator == "":
        page.get_by_role("button", name="Take control").click()
        wait_until(lambda: app.loop.latest().operator != "", what="taking control")
    expect(page.get_by_role("button", name="Start")).to_be_enabled(timeout=UI_TIMEOUT_MS)


def feature_goal_applied(app):
    """The loop's snapshot once it holds the last desired image points sent (a drag's last update)."""
    sent = [c for _, c in list(app.commands_received) if isinstance(c, cmd.SetFeatureTarget)]
    snap = app.loop.latest()
    return snap if sent and np.allclose(snap.s_goal, sent[-1].s_d, atol=1e-12) else None


def type_in(page, label: str, text: str, then: str | None = "Enter") -> None:
    """Types `text` key by key at a human pace into a field (replacing what it held), then `then` (a key)."""
    f = field(page, label)
    f.click()
    f.press("Control+a")
    f.press_sequentially(text, delay=HUMAN_KEY_DELAY_MS)
    if then:
        f.press(then)

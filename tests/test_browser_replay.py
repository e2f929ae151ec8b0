"""Recordings in a real browser (Debian Chromium, Playwright): the browser replay of a headless run and of a session
recorded before the rig, and the exported offline 3D replay. The live app's browser tests are tests/test_browser.py;
the fixtures and helpers are tests/browser_support.py."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from tests import browser_support
from tests.browser_support import (
    ARTIFACTS,
    UI_TIMEOUT_MS,
    UI_TIMEOUT_S,
    replay_page,
    status,
    wait_status,
    wait_unchanged,
    wait_until,
)

own_processes = browser_support.own_processes  # the module's fixtures
browser = browser_support.browser
new_context = browser_support.new_context

DOCS_UI = Path(__file__).resolve().parents[1] / "docs" / "ui.md"


def test_replay_a_recording_in_the_browser(new_context, tmp_path):
    """Issue 19, 11: in base-orientation mode the replay's feature error is '-', as in the live app; the modes the
    app offers are the ones docs/ui.md describes."""
    from app.cli import main
    from app.record.mcap_file import read_recording

    path = tmp_path / "pitch.mcap"
    assert main(["run", "scenarios/g1_pitch_90.toml", "--out", str(tmp_path / "o"), "--quiet", "--set",
                 "duration_s=12", "--record", str(path)]) == 0
    rec = read_recording(path)
    with replay_page(new_context, rec) as (replay, pg):
        assert status(pg, "Recorded time (s)") == f"{rec.steps[0].t:.2f}"
        assert status(pg, "Feature error") == "-"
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
    from app.ui.labels import MODE_LABELS

    docs = DOCS_UI.read_text()
    assert [m for m in MODE_LABELS.values() if m not in docs] == []


def test_a_session_recorded_before_the_rig_replays_in_the_browser(new_context):
    """A recording of the code before the rig took the step (tests/data/before_rig): it still loads and plays."""
    from app.record.mcap_file import read_recording

    rec = read_recording(Path(__file__).parent / "data" / "before_rig" / "session_g1_yaw.mcap")
    assert rec.complete and rec.metadata["kind"] == "session"
    with replay_page(new_context, rec) as (replay, pg):
        assert status(pg, "Recorded time (s)") == f"{rec.steps[0].t:.2f}"
        pg.get_by_role("button", name="Play").click()
        wait_until(lambda: replay.shown_index == len(rec.steps) - 1, what="playing to the end")
        wait_status(pg, "Recorded time (s)", lambda v: v == f"{rec.steps[-1].t:.2f}")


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

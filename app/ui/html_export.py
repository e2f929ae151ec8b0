"""The 3D part of `orbit-teleop export --html`: the recorded motion as a viser scene recording, played by viser's
offline player from `static/replay/`.

`replay.html` is standalone: the player, the recording (base64) and `embed.js`, which hands the recording to
the player in place of a fetch, so it opens from `file://` and plays offline. `recording.viser` and `index.html`
(the bare player) are there too, for serving a long recording instead of embedding it. The scene grows by ~0.5 MB
per second at 30 Hz, so frames are taken at `rate_hz` over [`start_s`, `end_s`], within the recorded steps (a
recording started mid-session begins at its first step's time, not at 0: the replay loops over what was recorded).
"""

from __future__ import annotations

import base64
import contextlib
import io
from pathlib import Path

import numpy as np
import pinocchio as pin
import viser

from app.config.paths import STATIC_DIR
from app.model.capsules import CapsuleSet
from app.model.frames import wxyz_from_rotation
from app.model.robot_model import RobotModel
from app.record.mcap_file import Recording
from app.server.snapshot import CapsuleView
from app.ui.capsule_view import CapsuleLayer
from app.ui.robot_view import RobotView
from app.ui.world_view import VIEWER_POSITION, add_goal_frame, add_world, free_port

PLAYER_DIR = STATIC_DIR / "replay"
PLAYER = PLAYER_DIR / "viser_player.html"
EMBED_SCRIPT = PLAYER_DIR / "embed.js"


def write_html_replay(rec: Recording, out: Path, rate_hz: float = 15.0, start_s: float = 0.0,
                      end_s: float | None = None) -> list[Path]:
    for asset in (PLAYER, EMBED_SCRIPT):
        if not asset.is_file():
            raise RuntimeError(f"the 3D replay player is incomplete: {asset} is missing (see static/replay/README.md)")
    t = np.array([s.t for s in rec.steps])
    start_s = max(start_s, float(t[0]))
    end_s = float(t[-1]) if end_s is None else min(end_s, float(t[-1]))
    if not 0 < rate_hz <= 100 or start_s >= end_s:
        raise ValueError(f"need 0 < rate <= 100 Hz and start < end (got {rate_hz}, {start_s}, {end_s})")
    robot = RobotModel.load(rec.metadata["robot"])
    caps = CapsuleSet(robot.model, robot.config.capsules, robot.config.pairs)
    data = robot.model.createData()
    settings = rec.metadata.get("settings", {})
    d_s, d_act = float(settings.get("d_s", 0.03)), float(settings.get("d_activation", 0.15))
    with contextlib.redirect_stdout(io.StringIO()):  # viser prints its address panel, meaningless here
        server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        add_world(server)
        server.initial_camera.position = VIEWER_POSITION
        server.initial_camera.look_at = (0.0, 0.0, 0.0)
        view = RobotView(server, robot)
        q0 = np.asarray(rec.steps[0].q)
        capsules = CapsuleLayer(server, CapsuleView.at(caps, robot.model, data, q0, d_act))
        goal = add_goal_frame(server)
        serializer = server.get_scene_serializer()
        times = np.arange(start_s, end_s + 1e-9, 1.0 / rate_hz)
        for k, tk in enumerate(times):
            i = int(np.clip(np.searchsorted(t, tk, side="right") - 1, 0, len(t) - 1))
            step = rec.steps[i]
            q = np.asarray(step.q)
            view.update(q)
            capsules.update(CapsuleView.at(caps, robot.model, data, q, d_act), d_s, d_act)
            goal.position = q[:3]
            if step.goal_rpy is not None:
                goal.wxyz = wxyz_from_rotation(pin.rpy.rpyToMatrix(*step.goal_rpy))
            if k + 1 < len(times):
                serializer.insert_sleep(1.0 / rate_hz)
        out.mkdir(parents=True, exist_ok=True)
        recording = out / "recording.viser"
        recording.write_bytes(serializer.serialize())
    finally:
        with contextlib.redirect_stdout(io.StringIO()):
            server.stop()
    player_html = PLAYER.read_text(encoding="utf-8")
    player = out / "index.html"
    player.write_text(player_html, encoding="utf-8")
    standalone = out / "replay.html"
    standalone.write_text(standalone_page(player_html, recording.read_bytes()), encoding="utf-8")
    readme = out / "README.txt"
    what = f"{rec.metadata.get('scenario_name') or rec.metadata.get('kind')} on {rec.metadata.get('robot')}"
    readme.write_text(f"3D replay of {what}, {start_s:g}-{end_s:g} s at {rate_hz:g} Hz.\n"
                      "Open replay.html in a browser: it holds the player and the recording, and plays offline.\n"
                      "Or serve the bare player and the recording file:\n"
                      f"  python -m http.server -d {out} 8000\n"
                      "  then http://localhost:8000/?playbackPath=recording.viser\n")
    return [standalone, recording, player, readme]


def standalone_page(player_html: str, recording: bytes) -> str:
    """The player with the recording and the script that feeds it to the player, ahead of the player's own."""
    if "<head>" not in player_html:
        raise RuntimeError(f"{PLAYER} has no <head>: not viser's player (see static/replay/README.md)")
    embedded = (f'<script id="orbit-recording" type="application/octet-stream">'
                f'{base64.b64encode(recording).decode("ascii")}</script>'
                f'<script>{EMBED_SCRIPT.read_text(encoding="utf-8")}</script>')
    return player_html.replace("<head>", "<head>" + embedded, 1)


def html_window(html: bool, rate_hz, from_s, to_s, end_s: float) -> tuple[float, float, float]:
    """The 3D replay's rate and time range, checked before anything is written; each error names its option."""
    from app.config.errors import ConfigError
    from app.config.fields import check_float

    given = [name for name, value in (("--html-rate", rate_hz), ("--html-from", from_s), ("--html-to", to_s))
             if value is not None]
    if given and not html:
        raise ConfigError(given[0], "only with --html (the 3D replay)")
    rate = check_float("--html-rate", 15.0 if rate_hz is None else rate_hz, positive=True, maximum=100.0)
    start = check_float("--html-from", 0.0 if from_s is None else from_s, minimum=0.0)
    if start >= end_s:
        raise ConfigError("--html-from", f"{start:g} s is not before the end of the recording ({end_s:g} s)")
    end = end_s if to_s is None else check_float("--html-to", to_s)
    if end <= start:
        raise ConfigError("--html-to", f"{end:g} s must be after --html-from ({start:g} s)")
    return rate, start, min(end, end_s)

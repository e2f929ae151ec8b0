"""Recordings: a run recorded to MCAP replays bit for bit; a killed recording opens and recovers; damaged or
foreign files get clear errors."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from app.cli import main
from app.record.mcap_file import (
    COMMAND_TOPIC,
    STEP_CHANNELS,
    STEP_TOPIC,
    TF_TOPIC,
    TREE_TOPIC,
    RecordingError,
    SessionWriter,
    check_indexed,
    read_recording,
    rewrite,
)
from app.verify import verify


def test_a_recording_names_the_projects_robot_by_its_path_in_the_project(recorded, tmp_path):
    """No machine's path in a file that is shared (or committed as test data); a robot of the user's own keeps its."""
    from app.record.metadata import _portable

    assert read_recording(recorded).metadata["robot_config_dir"] == "robot_models/g1"
    assert _portable(tmp_path) == str(tmp_path)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    d = tmp_path_factory.mktemp("rec")
    path = d / "yaw.mcap"
    assert main(["run", "scenarios/g1_yaw_90.toml", "--out", str(d / "out"), "--quiet", "--set", "duration_s=30",
                 "--record", str(path)]) == 0
    return path


def test_a_recorded_run_replays_identically(recorded, capsys):
    rec = read_recording(recorded)
    assert rec.complete and len(rec.steps) == 3000
    assert rec.metadata["kind"] == "scenario" and rec.metadata["robot"] == "g1"
    assert rec.metadata["versions"]["pin"] and rec.metadata["git_revision"]
    assert rec.other_topics[TF_TOPIC] == 3000 and rec.other_topics[TREE_TOPIC] == 751  # 25 Hz over 0.01-30 s
    assert check_indexed(recorded) == 5 * 3000 + 3000 + 751
    assert main(["replay", str(recorded), "--verify"]) == 0
    assert "identical: 3000 steps" in capsys.readouterr().out
    size_mb_per_min = recorded.stat().st_size / 1e6 * 60 / 30
    assert size_mb_per_min < 15


def test_verify_sees_a_different_run(recorded, tmp_path):
    rec = read_recording(recorded)
    rec.metadata["scenario_data"]["k_posture"] = 2.0
    result = verify(rec)
    assert not result.identical and result.max_q_difference > 0 and result.first_difference_step is not None
    assert "DIFFERENT" in result.describe()


def test_a_truncated_file_reads_what_was_flushed_and_recovers(recorded, tmp_path, capsys):
    full = read_recording(recorded)
    path = tmp_path / "chunked.mcap"
    w = SessionWriter(path, full.metadata, chunk_size=64 << 10)  # many chunks, as a long session has
    for step in full.steps:
        w.step(step)
    w.close()
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    rec = read_recording(cut)
    assert not rec.complete and ("early" in rec.problem or "summary" in rec.problem)
    assert 0 < len(rec.steps) < 3000
    assert main(["replay", str(cut), "--verify"]) == 0, "the readable prefix replays identically"
    assert "ends early" in capsys.readouterr().err
    assert main(["recover", str(cut)]) == 0
    fixed = read_recording(cut)
    assert fixed.complete and len(fixed.steps) == len(rec.steps)
    assert check_indexed(cut) == 6 * len(rec.steps) + fixed.other_topics[TREE_TOPIC]


def test_a_headless_recording_cut_anywhere_keeps_all_but_its_last_second(recorded, tmp_path, capsys):
    """A headless run goes ~50x faster than real time: its chunks are closed every simulated second too, so a
    cut file keeps everything before its last chunk; `recover` keeps the damaged original and its permissions,
    and its result verifies as the prefix it is."""
    data = recorded.read_bytes()
    for fraction in (0.3, 0.6, 0.9):
        cut = tmp_path / f"cut{int(fraction * 100)}.mcap"
        cut.write_bytes(data[: int(len(data) * fraction)])
        steps = len(read_recording(cut).steps)
        assert fraction * 3000 - 250 <= steps < fraction * 3000 + 100, (fraction, steps)
    cut = tmp_path / "cut60.mcap"
    cut.chmod(0o644)
    before = cut.read_bytes()
    assert main(["recover", str(cut)]) == 0
    assert "damaged original kept" in capsys.readouterr().out
    assert (tmp_path / "cut60.damaged.mcap").read_bytes() == before
    assert cut.stat().st_mode & 0o777 == 0o644
    fixed = read_recording(cut)
    assert fixed.complete and fixed.metadata["recovered"]
    assert main(["replay", str(cut), "--verify"]) == 0, "a recovered file is the prefix of its run"
    mtime = cut.stat().st_mtime_ns
    assert main(["recover", str(cut)]) == 0 and cut.stat().st_mtime_ns == mtime, "a complete file is left alone"
    assert "left as it is" in capsys.readouterr().out


def test_a_file_with_no_readable_step_is_refused_not_verified(recorded, tmp_path, capsys):
    rec = read_recording(recorded)
    w = SessionWriter(tmp_path / "empty.mcap", rec.metadata)
    head = tmp_path / "head.mcap"  # killed before its first step was flushed: the header and the metadata only
    head.write_bytes((tmp_path / "empty.mcap").read_bytes())
    w.close()
    assert main(["replay", str(tmp_path / "empty.mcap"), "--verify"]) == 2
    assert "no control steps" in capsys.readouterr().err
    assert len(read_recording(head).steps) == 0
    before = head.read_bytes()
    assert main(["recover", str(head)]) == 2
    assert "nothing readable" in capsys.readouterr().err and head.read_bytes() == before


def test_export_options_are_checked_before_anything_is_written(recorded, tmp_path, capsys):
    out = tmp_path / "export"
    for args, option in ((["--html", "--html-rate", "0"], "--html-rate"), (["--html", "--html-from", "100"],
                         "--html-from"), (["--html", "--html-to", "-1"], "--html-to"),
                         (["--html-rate", "10"], "--html-rate"), (["--html", "--html-rate", "nan"], "--html-rate")):
        assert main(["export", str(recorded), "--out", str(out), *args]) == 2, args
        assert f"error: {option}:" in capsys.readouterr().err, args
        assert not out.exists(), args


def test_verify_names_robot_files_that_changed_since_the_recording(recorded):
    rec = read_recording(recorded)
    assert set(rec.metadata["robot_files"]) == {"robot.toml", "capsules.toml", "gaits.toml"}
    from app.verify import changed_robot_files

    assert changed_robot_files(rec) == []
    rec.metadata["robot_files"]["capsules.toml"] += "# edited\n"
    assert changed_robot_files(rec) == ["capsules.toml"]


def test_foreign_and_damaged_files_get_clear_errors(tmp_path, capsys):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(os.urandom(2000))
    with pytest.raises(RecordingError, match="not an MCAP"):
        read_recording(junk)
    assert main(["replay", str(junk), "--verify"]) == 2
    assert "not an MCAP" in capsys.readouterr().err
    from mcap.writer import Writer

    foreign = tmp_path / "foreign.mcap"
    with open(foreign, "wb") as f:
        w = Writer(f)
        w.start()
        w.finish()
    with pytest.raises(RecordingError, match="without Orbit Teleop metadata"):
        read_recording(foreign)
    assert main(["replay", str(tmp_path / "missing.mcap"), "--verify"]) == 2
    assert "cannot read" in capsys.readouterr().err


def test_sigkill_during_a_served_session_loses_at_most_the_last_second(tmp_path):
    """A session recorded by the loop's recorder process; the whole process group killed mid-run."""
    path = tmp_path / "killed.mcap"
    script = textwrap.dedent(f"""
        import sys, time
        from app.server import commands as cmd
        from app.server.loop import LoopProcess, LoopSpec
        if __name__ == "__main__":
            lp = LoopProcess(LoopSpec(robot="g1", speed=2.0, record_path={str(path)!r})).start()
            lp.request(cmd.SetOrientationTarget((0.0, 0.3, 0.8)))
            lp.request(cmd.Start())
            while True:
                print(lp.latest().steps, flush=True)
                time.sleep(0.05)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True, start_new_session=True,
                            cwd=os.getcwd())
    last = 0
    deadline = time.monotonic() + 60
    while last < 600 and time.monotonic() < deadline and proc.poll() is None:
        line = proc.stdout.readline()
        if line.strip().isdigit():
            last = int(line)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(10)
    assert last >= 600, "the session did not run"
    rec = read_recording(path)
    assert not rec.complete
    assert len(rec.steps) >= last - 2 * 100 * 1.2, (len(rec.steps), last)  # 1 s flushes at 2x speed, 100 Hz
    assert [c["name"] for c in rec.commands][:2] == ["SetOrientationTarget", "Start"]
    assert verify(rec).identical
    rewrite(rec, tmp_path / "fixed.mcap")
    assert read_recording(tmp_path / "fixed.mcap").complete


def test_writer_output_is_plain_json_on_named_topics(tmp_path):
    from app.record.records import StepRecord

    w = SessionWriter(tmp_path / "x.mcap", {"kind": "scenario"})
    w.step(StepRecord(step=1, t=0.01, q=[0.1] * 7, v=[0.0] * 6, mode="base_orientation", run_state="running",
                      qp_status="ok", orientation_error=0.1, feature_error=0.0, momentum_norm=0.0,
                      momentum_residual=0.0, min_distance=float("inf"), step_ms=0.2))
    w.close()
    from mcap.reader import make_reader

    with open(tmp_path / "x.mcap", "rb") as f:
        topics = {ch.topic: json.loads(msg.data) for _, ch, msg in make_reader(f).iter_messages()}
    assert set(topics) == {*STEP_CHANNELS, TF_TOPIC}
    assert topics["/metrics"]["min_distance"] is None and topics[TF_TOPIC]["child_frame_id"] == "base"
    assert topics[STEP_TOPIC]["q"] == [0.1] * 7 and "min_distance" not in topics[STEP_TOPIC]
    assert all(m["step"] == 1 and m["t"] == 0.01 for name, m in topics.items() if name in STEP_CHANNELS)
    assert COMMAND_TOPIC not in STEP_CHANNELS


def _violations(value, schema: dict, where: str = "") -> list[str]:
    """What of a JSON value breaks a JSON schema (the parts Foxglove's schemas use: type, properties,
    required, minimum, maximum)."""
    kinds = {"object": dict, "string": str, "array": list, "boolean": bool}
    kind = schema.get("type")
    if kind in ("number", "integer"):
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        if kind == "integer":
            ok = ok and float(value).is_integer()
        if not ok:
            return [f"{where}: {value!r} is not {kind}"]
        low, high = schema.get("minimum", -float("inf")), schema.get("maximum", float("inf"))
        return [] if low <= value <= high else [f"{where}: {value} outside [{low}, {high}]"]
    if kind in kinds and not isinstance(value, kinds[kind]):
        return [f"{where}: {value!r} is not {kind}"]
    if kind == "array":
        return [v for k, item in enumerate(value) for v in _violations(item, schema.get("items", {}), f"{where}[{k}]")]
    out = [f"{where}.{k}: missing" for k in schema.get("required", []) if k not in value]
    for key, sub in schema.get("properties", {}).items():
        if isinstance(value, dict) and key in value:
            out += _violations(value[key], sub, f"{where}.{key}")
    return out


def test_tf_is_a_foxglove_frame_transform_channel(recorded):
    """Foxglove's 3D panel reads `/tf` by its schema name and JSON: every message meets Foxglove's published
    schema, stamped with its log time, and carries the recorded base pose."""
    from mcap.reader import make_reader

    from app.record.mcap_file import TF_SCHEMA

    official = json.loads((Path(__file__).parent / "data" / "foxglove.FrameTransform.json").read_text())
    assert TF_SCHEMA == official
    steps = read_recording(recorded).steps
    n = 0
    with open(recorded, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(topics=[TF_TOPIC]):
            assert (schema.name, schema.encoding, channel.message_encoding) == (
                "foxglove.FrameTransform", "jsonschema", "json")
            tf = json.loads(message.data)
            assert _violations(tf, json.loads(schema.data)) == []
            assert tf["timestamp"]["sec"] * 1_000_000_000 + tf["timestamp"]["nsec"] == message.log_time
            q = steps[n].q
            assert [tf["translation"][k] for k in "xyz"] + [tf["rotation"][k] for k in "xyzw"] == q[:7]
            n += 1
    assert n == len(steps) == 3000
    assert _violations({"timestamp": {"sec": 1, "nsec": -1}}, official) != []


def test_tf_tree_carries_every_link_frame_at_the_recorded_q(recorded):
    """`/tf_tree` (Foxglove's FrameTransforms, checked against its published schema) composes, from world through
    the joints, to Pinocchio's placement of every link at the recorded configuration."""
    import numpy as np
    import pinocchio as pin
    from mcap.reader import make_reader

    from app.model.robot_model import RobotModel

    official = json.loads((Path(__file__).parent / "data" / "foxglove.FrameTransforms.json").read_text())
    steps = {round(s.t * 1e9): s for s in read_recording(recorded).steps}
    robot = RobotModel.load("g1")
    data = robot.model.createData()
    seen = 0
    with open(recorded, "rb") as f:
        for schema, _, message in make_reader(f).iter_messages(topics=[TREE_TOPIC]):
            assert (schema.name, json.loads(schema.data)) == ("foxglove.FrameTransforms", official)
            tree = json.loads(message.data)
            assert _violations(tree, official) == []
            if seen % 150 == 0:
                pin.forwardKinematics(robot.model, data, np.asarray(steps[message.log_time].q))
                pose = {"world": pin.SE3.Identity()}
                for tf in tree["transforms"]:  # parents come before their children
                    r = tf["rotation"]
                    M = pin.XYZQUATToSE3([*(tf["translation"][k] for k in "xyz"), r["x"], r["y"], r["z"], r["w"]])
                    pose[tf["child_frame_id"]] = pose[tf["parent_frame_id"]] * M
                assert len(tree["transforms"]) == robot.model.njoints - 1
                for j in range(1, robot.model.njoints):
                    link = next(fr.name for fr in robot.model.frames
                                if fr.type == pin.FrameType.BODY and fr.parentJoint == j)
                    assert np.allclose(pose[link].homogeneous, data.oMi[j].homogeneous, atol=1e-12), link
            seen += 1
    assert seen == 751


def test_a_recording_started_mid_session_replays_from_its_prelude(tmp_path):
    from app.server import commands as cmd
    from app.server.loop import LoopProcess, LoopSpec

    with LoopProcess(LoopSpec(robot="g1", speed=5.0, record_dir=str(tmp_path))) as lp:
        assert lp.request(cmd.SetOrientationTarget((0.0, 0.2, 0.6))).ok
        assert lp.request(cmd.Start()).ok
        lp.wait_for(lambda s: s.t > 1.0)
        assert lp.request(cmd.SetGains(k_posture=2.0)).ok
        assert lp.request(cmd.Pause()).ok
        assert lp.request(cmd.Step(7)).ok
        reply = lp.request(cmd.StartRecording("mid"))
        assert reply.ok and reply.message.endswith("mid.mcap"), reply.message
        assert lp.latest().recording.endswith("mid.mcap")
        assert not lp.request(cmd.StartRecording("../escape")).ok
        assert lp.request(cmd.Start()).ok
        lp.wait_for(lambda s: s.t > 2.0)
        assert lp.request(cmd.SetOrientationTarget((0.0, 0.0, -0.4))).ok
        assert lp.request(cmd.Reset()).ok
        assert lp.request(cmd.SetOrientationTarget((0.0, 0.0, 0.4))).ok
        assert lp.request(cmd.Start()).ok
        lp.wait_for(lambda s: s.t > 1.0)
        assert lp.request(cmd.StopRecording()).ok
        deadline = time.monotonic() + 20
        done = []
        while not done and time.monotonic() < deadline:
            done = lp.finished_recordings()
            time.sleep(0.05)
    path, ok, _ = done[0]
    assert ok and path.endswith("mid.mcap")
    rec = read_recording(path)
    assert rec.complete and rec.metadata["start_step"] > 100 and len(rec.metadata["prelude"]) >= 4
    assert rec.commands[0]["name"] == "StartRecording"
    result = verify(rec)
    assert result.identical, result.describe()


def test_export_writes_the_series_and_the_plots(recorded, tmp_path, capsys):
    import csv

    from PIL import Image

    out = tmp_path / "export"
    assert main(["export", str(recorded), "--out", str(out)]) == 0
    with open(out / "time_series.csv") as f:
        rows = list(csv.reader(f))
    assert len(rows) == 3001 and rows[0][:3] == ["t", "orientation_error_deg", "feature_error"]
    assert rows[-1][0] == "30.0" and rows[1][0] == "0.01"
    assert float(rows[1][1]) > 80.0 > float(rows[-1][1])
    assert {r[2] for r in rows[1:]} == {""}, "no feature error in an orientation run: empty, not 0"
    assert len(rows[1]) == len(rows[0]) == 10 + 7 + 29
    for name in ("orientation_error", "momentum", "min_distance", "joint_positions"):
        with Image.open(out / f"{name}.png") as im:
            assert im.size[0] > 500
        assert (out / f"{name}.svg").read_text().lstrip().startswith("<?xml")
    assert not (out / "feature_error.png").exists(), "no empty feature error plot for an orientation run"
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not a recording")
    assert main(["export", str(junk), "--out", str(out)]) == 2
    assert "not an MCAP" in capsys.readouterr().err


def test_a_corrupted_file_reads_its_good_part_without_crashing(recorded, tmp_path):
    full = read_recording(recorded)
    path = tmp_path / "chunked.mcap"
    w = SessionWriter(path, full.metadata, chunk_size=64 << 10)
    for step in full.steps:
        w.step(step)
    w.close()
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle:middle + 64] = os.urandom(64)
    bad = tmp_path / "corrupted.mcap"
    bad.write_bytes(bytes(data))
    rec = read_recording(bad)
    assert not rec.complete and rec.problem
    assert 0 < len(rec.steps) < len(full.steps)
    assert verify(rec).identical, "the steps before the damage replay identically"


def test_the_replay_player_in_static_is_the_installed_viser_client():
    """The exported 3D replay plays `.viser` files written by the installed viser: its player must be the same
    build (after a viser upgrade, static/replay/README.md says what to copy)."""
    from importlib import resources

    from app.ui.html_export import PLAYER

    installed = resources.files("viser") / "client" / "build" / "index.html"
    assert PLAYER.read_bytes() == installed.read_bytes(), f"{PLAYER} is not the installed viser's client build"


def test_the_standalone_replay_page_carries_the_recording():
    import base64
    import re

    from app.ui.html_export import EMBED_SCRIPT, PLAYER, standalone_page

    recording = bytes(range(256)) * 40
    page = standalone_page(PLAYER.read_text(encoding="utf-8"), recording)
    embedded = re.search(r'<script id="orbit-recording" type="application/octet-stream">([^<]*)</script>', page)
    assert embedded and base64.b64decode(embedded.group(1)) == recording
    assert page.index(EMBED_SCRIPT.read_text(encoding="utf-8")) < page.index("<script data-p=")
    with pytest.raises(RuntimeError, match="not viser's player"):
        standalone_page("<html>nothing</html>", recording)


def test_a_recording_of_the_first_format_still_reads(recorded, tmp_path):
    """Format 1 put a whole step on /robot/state: such files read as they did."""
    from mcap.writer import Writer

    full = read_recording(recorded)
    old = tmp_path / "format1.mcap"
    with open(old, "wb") as f:
        w = Writer(f)
        w.start(profile="orbit-teleop", library="orbit-teleop")
        sid = w.register_schema("orbit_teleop.StepRecord", "jsonschema", b"{}")
        ch = w.register_channel(STEP_TOPIC, "json", sid)
        w.add_metadata("orbit-teleop", {"json": json.dumps({**full.metadata, "format": 1})})
        for s in full.steps[:50]:
            ns = round(s.t * 1e9)
            w.add_message(ch, log_time=ns, publish_time=ns, data=json.dumps(s.to_json()).encode())
        w.finish()
    rec = read_recording(old)
    assert rec.complete and rec.steps == full.steps[:50]


def test_steps_are_joined_in_order_when_a_reset_starts_the_count_again(tmp_path):
    """A session's Reset starts its step count and clock again: the reader joins each step's channel messages by
    order, so steps with the same number stay apart."""
    from app.record.records import StepRecord

    w = SessionWriter(tmp_path / "reset.mcap", {"kind": "session"})
    written = []
    for n, step in enumerate([1, 2, 3, 1, 2]):
        rec = StepRecord(step=step, t=0.01 * step, q=[float(n)] * 7, v=[0.0] * 6, mode="base_orientation",
                         run_state="running", qp_status="ok", orientation_error=0.1 * n, feature_error=0.0,
                         momentum_norm=0.0, momentum_residual=0.0, min_distance=0.05, step_ms=0.2)
        w.step(rec)
        written.append(rec)
    w.close()
    steps = read_recording(tmp_path / "reset.mcap").steps
    assert [(s.step, s.q[0], s.orientation_error) for s in steps] == [
        (r.step, r.q[0], r.orientation_error) for r in written]

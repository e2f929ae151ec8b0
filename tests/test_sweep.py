"""Sweeps: variants and ids, bad input, and real runs on Ray (a two-node cluster on this machine, a local
instance started by the sweep itself), with node loss, Ctrl-C, a SIGKILLed driver and resume."""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shlex
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.config.scenario import Scenario, load_scenario, parse_scenario
from app.sweep import cluster
from app.sweep.ids import resolved_scenario, variant_id
from app.sweep.results import collect_rows, is_done, make_record, read_run, read_table, write_run
from app.sweep.spec import load_sweep, so3_targets
from app.sweep.task import WorkerRobots, run_variant

ROOT = Path(__file__).resolve().parents[1]
BASE = ROOT / "scenarios" / "g1_yaw_90.toml"
VS_BASE = ROOT / "scenarios" / "g1_vs_pan25_tilt10.toml"
VARIANTS = 30
TIMING = ("step_time_ms_median", "step_time_ms_p99")
NODE_START_S = 120.0


def write_sweep(directory: Path, body: str, base: Path = BASE, name: str = "sweep.toml") -> Path:
    path = directory / name
    path.write_text(f'scenario = "{base}"\n{body}')
    return path


SWEEP_30 = """
[set]
duration_s = 2.0
[vary]
k_orientation = [2.0, 3.0]
[targets]
sampler = "so3"
count = 15
seed = 3
"""


def wait_for(condition, timeout_s: float, what: str, poll_s: float = 0.2):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(poll_s)
    raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")


def cli(*args: str, env: dict | None = None, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "app.cli", *args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def done_records(out: Path) -> list[dict]:
    runs = out / "runs"
    if not runs.is_dir():
        return []
    return [r for p in runs.iterdir() if not p.name.startswith(".") and (r := read_run(out, p.name)) is not None]


def without_timing(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k not in TIMING}


def ray_processes_of(temp_root: str) -> list[int]:
    """Processes whose command line names a directory under `temp_root` (Ray's own processes all do)."""
    pids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/cmdline", "rb") as f:
                    if temp_root.encode() in f.read():
                        pids.append(int(entry))
            except OSError:
                pass
    return pids


def sweep_ray_dirs() -> set[str]:
    return {p for p in os.listdir(tempfile.gettempdir()) if p.startswith("orbit-sweep-ray-")}


# ---- variants, ids, bad input (no Ray) ----

def test_ids_come_from_the_resolved_scenario(tmp_path):
    """A default written out or left implicit gives the same id; name and description do not count; any
    resolved field does, including every settings field (so a key added later is part of the id)."""
    sc = load_scenario(BASE)
    same = dict(sc.data, name="other", description="another text")
    assert variant_id(parse_scenario(same)) == variant_id(sc)
    implicit = {k: v for k, v in sc.data.items() if k not in ("eps", "k_posture")}
    assert variant_id(parse_scenario(implicit)) == variant_id(sc)
    assert variant_id(parse_scenario(dict(sc.data, d_s=0.031))) != variant_id(sc)
    resolved = resolved_scenario(sc)
    names = {f.name for f in dataclasses.fields(Scenario)} - {"name", "source", "data", "settings"}
    settings = {f.name.rstrip("_") for f in dataclasses.fields(sc.settings)}
    assert names - {"target"} <= set(resolved) and settings <= set(resolved)
    assert resolved["target"]["base_rpy_deg"] == pytest.approx([0.0, 0.0, 90.0])
    assert re.fullmatch(r"[0-9a-f]{12}", variant_id(sc))


def test_so3_targets_are_seeded_and_within_bounds():
    a, b = so3_targets(50, 1), so3_targets(50, 1)
    assert a == b and a != so3_targets(50, 2)
    assert all(-180.0 <= x <= 180.0 for rpy in a for x in rpy)


def test_dry_run_validates_prints_ids_and_writes_nothing(tmp_path, capsys):
    path = write_sweep(tmp_path, SWEEP_30)
    out = tmp_path / "out"
    before = sweep_ray_dirs()
    assert main(["sweep", str(path), "--out", str(out), "--dry-run"]) == 0
    text = capsys.readouterr().out
    ids = [v.id for v in load_sweep(path).variants]
    assert f"{VARIANTS} variants" in text and len(set(ids)) == VARIANTS
    assert all(i in text for i in ids[:10]) and not any(i in text for i in ids[10:])
    assert not out.exists() and sweep_ray_dirs() == before


@pytest.mark.parametrize(("body", "base", "named"), [
    ("[vary]\nk_orientation = [1.0, -1.0]\n", BASE, "vary.k_orientation[1]"),
    ("[vary]\nk_orientaton = [1.0]\n", BASE, "vary.k_orientaton"),
    ("[set]\nduration = 2.0\n", BASE, "set.duration"),
    ("[variations]\nd_s = [0.02]\n", BASE, "variations"),
    ("[vary]\nd_s = []\n", BASE, "vary.d_s"),
    ('[targets]\nsampler = "so3"\ncount = 0\n', BASE, "targets.count"),
    ('[targets]\nsampler = "axis_grid"\naxes = 4\nangles_deg = [90.0, 400.0]\n', BASE, "targets.angles_deg[1]"),
    ('[targets]\nsampler = "so3"\ncount = 3\n', VS_BASE, "targets"),
    ('[vary]\nsolver = ["daqp", "no-such-solver"]\n', BASE, "vary.solver[1]"),
    ("[vary]\nd_s = [0.02, 0.03]\nk_orientation = [2.0, 2.0]\n", BASE, "vary.k_orientation[1]"),
    ("[set]\nd_s = 0.02\n[vary]\nd_s = [0.03]\n", BASE, "vary.d_s"),
])
def test_bad_sweeps_exit_2_naming_the_key(tmp_path, capsys, body, base, named):
    path = write_sweep(tmp_path, body, base)
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert f"{named}:" in err, err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(("option", "value"), [("--address", "nohost"), ("--address", "host:99999"),
                                               ("--workers", "0")])
def test_bad_options_exit_2_before_anything_is_written(tmp_path, capsys, option, value):
    path = write_sweep(tmp_path, SWEEP_30)
    assert main(["sweep", str(path), "--out", str(tmp_path / "out"), option, value]) == 2
    assert f"{option}:" in capsys.readouterr().err and not (tmp_path / "out").exists()


def test_node_versions_must_match():
    cluster.check_versions({"a" * 56: "0.1.0+x", "b" * 56: "0.1.0+x"}, "0.1.0+x")
    with pytest.raises(Exception, match="--address: every node must run") as e:
        cluster.check_versions({"a" * 56: "0.1.0+x", "b" * 56: "0.1.0+y"}, "0.1.0+x")
    assert "node bbbbbbbb: 0.1.0+y" in str(e.value)


def test_a_silent_address_exits_2_naming_it(tmp_path):
    path = write_sweep(tmp_path, SWEEP_30)
    t0 = time.monotonic()
    p = cli("sweep", str(path), "--out", str(tmp_path / "out"), "--address", f"127.0.0.1:{cluster.free_port()}")
    _, err = p.communicate(timeout=120)
    assert p.returncode == 2 and "--address" in err and "15 s" in err, err
    assert time.monotonic() - t0 >= cluster.ADDRESS_TIMEOUT_S


def test_ctrl_c_on_a_local_sweep_exits_130_and_stops_its_own_ray(tmp_path):
    path = write_sweep(tmp_path, SWEEP_30.replace("seed = 3", "seed = 5"))
    out = tmp_path / "out"
    before = sweep_ray_dirs()
    p = cli("sweep", str(path), "--out", str(out), "--workers", "1", "--keep-trajectories")
    new = wait_for(lambda: sweep_ray_dirs() - before, 120, "the local Ray instance")
    wait_for(lambda: p.poll() is not None or len(done_records(out)) >= 2, 300, "the first results")
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    temp = os.path.join(tempfile.gettempdir(), next(iter(new)))
    assert not ray_processes_of(temp) and not os.path.exists(temp)  # stopped before the driver exits
    done = done_records(out)
    assert 2 <= len(done) < VARIANTS and len(read_table(out)) == len(done)
    assert (out / "report.md").is_file()
    for r in done:  # --keep-trajectories: the driver wrote each one beside its result
        with np.load(out / "runs" / r["id"] / "trajectory.npz") as npz:
            assert npz["q"].shape[0] == r["summary"]["steps"] + 1


class FailingRobots(WorkerRobots):
    def get(self, name):
        raise RuntimeError("the robot exploded")


def test_a_variant_that_raises_is_recorded_failed_and_runs_again(tmp_path):
    variant = load_sweep(write_sweep(tmp_path, SWEEP_30)).variants[0]
    outcome = run_variant(FailingRobots(), variant.scenario, False)
    assert outcome["status"] == "failed" and "RuntimeError: the robot exploded" in outcome["error"]
    record = make_record(variant, "v1", outcome)
    write_run(tmp_path, record)
    (row,) = collect_rows(tmp_path, [variant.id], ("k_orientation",))
    assert row["status"] == "failed" and "the robot exploded" in row["error"] and row.get("steps") is None
    assert row["vary.k_orientation"] == 2.0 and row["rotation_angle_deg"] > 0.0
    assert not is_done(read_run(tmp_path, variant.id), "v1")
    assert is_done(dict(record, status="ok"), "v1") and not is_done(dict(record, status="ok"), "v2")


# ---- a real two-node cluster ----

class Node:
    """One `ray start --block` in a session of its own, stopped by killing its process group and session."""

    def __init__(self, temp_dir: Path, env: dict, head_port: int | None = None, address: str | None = None):
        temp_dir.mkdir(parents=True, exist_ok=True)
        self.log = temp_dir / "start.log"
        with open(self.log, "w") as log:
            self.proc = subprocess.Popen(cluster.node_command(str(temp_dir / "ray"), 1, head_port, address),
                                         stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
        wait_for(lambda: "Ray runtime started" in self.log.read_text() or self.proc.poll() is not None,
                 NODE_START_S, "ray start")
        assert self.proc.poll() is None, self.log.read_text()[-3000:]

    def kill(self) -> None:
        cluster.kill_session(self.proc.pid, grace_s=0.0)
        self.proc.wait(timeout=30)


@pytest.fixture(scope="module")
def ray_cluster(tmp_path_factory):
    """A head and a second node, one CPU each, own ports, temp dirs and token; node deaths detected in ~3 s."""
    root = tmp_path_factory.mktemp("ray")
    short = Path(tempfile.mkdtemp(prefix="ots-"))  # Ray's socket paths must stay short
    env = dict(os.environ, RAY_AUTH_TOKEN_PATH=cluster.make_token(str(short)), RAY_health_check_period_ms="1000",
               RAY_health_check_timeout_ms="1000", RAY_health_check_failure_threshold="3")
    port = cluster.free_port()
    nodes = []
    try:
        nodes.append(Node(short / "head", env, head_port=port))
        nodes.append(Node(short / "node2", env, address=f"127.0.0.1:{port}"))
        yield {"address": f"127.0.0.1:{port}", "env": env, "nodes": nodes, "root": root}
    finally:
        for node in nodes:
            node.kill()
        assert not ray_processes_of(str(short))
        cluster.remove_dir(str(short))


@pytest.fixture(scope="module")
def cluster_sweep(ray_cluster):
    """The 30-variant sweep on the cluster; once the second node has finished some variants, it is killed."""
    tmp = ray_cluster["root"]
    node2 = ray_cluster["nodes"][1]
    # Node 2 starts its worker on demand, and on a busy machine the head can finish a short sweep alone before it
    # is up: small sweeps first, until node 2 has run a variant (its worker then stays, within Ray's soft limit).
    warm = write_sweep(tmp, SWEEP_30.replace("count = 15", "count = 2"), name="warm.toml")
    for attempt in range(10):
        w = cli("sweep", str(warm), "--out", str(tmp / f"warm{attempt}"), "--address", ray_cluster["address"],
                env=ray_cluster["env"])
        _, err = w.communicate(timeout=300)
        assert w.returncode == 0, err
        if any(r["worker"]["session"] == node2.proc.pid for r in done_records(tmp / f"warm{attempt}")):
            break
    else:
        pytest.fail("node 2 ran no variant of ten warm-up sweeps")
    path = write_sweep(tmp, SWEEP_30)
    out = tmp / "cluster"
    p = cli("sweep", str(path), "--out", str(out), "--address", ray_cluster["address"], env=ray_cluster["env"])
    try:
        wait_for(lambda: p.poll() is not None or sum(r["worker"]["session"] == node2.proc.pid
                                                     for r in done_records(out)) >= 3, 300, "node 2's results")
        assert p.poll() is None, p.communicate()
        killed_after = len(done_records(out))
        node2.kill()
        _, err = p.communicate(timeout=600)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, err
    return {"path": path, "out": out, "killed_after": killed_after, "node2": node2.proc.pid, "err": err}


def test_cluster_sweep_completes_with_every_variant_once(cluster_sweep):
    out = cluster_sweep["out"]
    rows = read_table(out)
    ids = [v.id for v in load_sweep(cluster_sweep["path"]).variants]
    assert sorted(r["id"] for r in rows) == sorted(ids) and len(rows) == VARIANTS
    assert all(r["status"] == "ok" for r in rows), [r["error"] for r in rows if r["status"] != "ok"]
    assert cluster_sweep["killed_after"] < VARIANTS
    assert f"{VARIANTS}/{VARIANTS} | ok {VARIANTS} | failed 0" in cluster_sweep["err"] and "ETA" in cluster_sweep["err"]
    records = done_records(out)
    assert {r["worker"]["session"] for r in records} >= {cluster_sweep["node2"]}
    with open(out / "results.csv") as f:
        assert len(f.read().strip().splitlines()) == VARIANTS + 1
    for r in rows:
        assert -180.0 <= r["target_yaw_deg"] <= 180.0 and 0.0 <= r["rotation_angle_deg"] <= 180.0
        assert r["vary.k_orientation"] in (2.0, 3.0) and "net_turn_z_deg" in r
    loads = {}
    for r in records:  # the robot is loaded once per worker process
        loads.setdefault(r["worker"]["pid"], set()).add(r["worker"]["robot_loads"])
    assert all(v == {1} for v in loads.values()), loads
    assert len(list((out / "plots").glob("*.png"))) == len(list((out / "plots").glob("*.svg"))) >= 4
    (out / "report.md").unlink()
    assert main(["sweep-report", str(out)]) == 0 and "reached" in (out / "report.md").read_text()


def test_cluster_rows_equal_the_run_commands_of_the_report(cluster_sweep, tmp_path):
    """The commands report.md gives (through the real CLI) and every variant in-process give the summaries
    the sweep recorded (step times aside)."""
    out = cluster_sweep["out"]
    commands = re.findall(r"^\s+(orbit-teleop run .+)$", (out / "report.md").read_text(), re.M)
    assert len(commands) == 5
    for command in commands[:2]:
        args = shlex.split(command)[1:]
        vid = args[args.index("--out") + 1].split("/")[-1]
        args[args.index("--out") + 1] = str(tmp_path / vid)
        p = subprocess.run([sys.executable, "-m", "app.cli", *args, "--quiet"], capture_output=True, text=True,
                           timeout=300)
        assert p.returncode == 0, p.stderr
        summary = json.loads((tmp_path / vid / "summary.json").read_text())
        assert without_timing(summary) == without_timing(read_run(out, vid)["summary"])
    from app.model.robot_model import RobotModel
    from app.runner.run import ScenarioRunner

    robot = RobotModel.load("g1")
    meta = json.loads((out / "sweep.json").read_text())
    for vid in meta["ids"]:
        summary = ScenarioRunner(load_scenario(BASE, meta["overrides"][vid]), robot).run().summary
        assert without_timing(json.loads(json.dumps(summary))) == without_timing(read_run(out, vid)["summary"]), vid


def test_ctrl_c_keeps_results_exits_130_and_leaves_a_joined_cluster_running(ray_cluster, cluster_sweep, tmp_path):
    path = write_sweep(tmp_path, SWEEP_30.replace("seed = 3", "seed = 4"))
    out = tmp_path / "out"
    p = cli("sweep", str(path), "--out", str(out), "--address", ray_cluster["address"], env=ray_cluster["env"])
    wait_for(lambda: p.poll() is not None or len(done_records(out)) >= 2, 300, "the first results")
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    done = done_records(out)
    assert 2 <= len(done) < VARIANTS and len(read_table(out)) == len(done)
    head = ray_cluster["nodes"][0]
    assert head.proc.poll() is None  # not a Ray the sweep started: left running
    wait_for(lambda: not running_tasks(head.proc.pid), 60, "the cancelled tasks to end")


def running_tasks(sid: int) -> list[int]:
    """A node's worker processes busy with a sweep task (Ray names them after the task)."""
    pids = []
    for pid in cluster.session_pids(sid):
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                if f.read().startswith(b"ray::sweep_variant"):
                    pids.append(pid)
        except OSError:
            pass
    return pids


def test_resume_after_a_sigkilled_driver_gives_the_uninterrupted_results(ray_cluster, cluster_sweep, tmp_path):
    """A local sweep (its own Ray) SIGKILLed mid-way leaves no Ray process; run again, it does only the rest,
    and its results equal the uninterrupted cluster sweep's."""
    out = tmp_path / "out"
    before = sweep_ray_dirs()
    p = cli("sweep", str(cluster_sweep["path"]), "--out", str(out), "--workers", "2")
    new = wait_for(lambda: sweep_ray_dirs() - before, 120, "the local Ray instance")
    wait_for(lambda: p.poll() is not None or len(done_records(out)) >= 4, 300, "the first results")
    assert p.poll() is None, p.communicate()
    p.kill()
    p.wait()
    temp = os.path.join(tempfile.gettempdir(), next(iter(new)))
    wait_for(lambda: not ray_processes_of(temp) and not os.path.exists(temp), 60, "the local Ray to be stopped")
    first = {r["id"]: r["version"] for r in done_records(out)}
    assert 4 <= len(first) < VARIANTS
    p = cli("sweep", str(cluster_sweep["path"]), "--out", str(out), "--address", ray_cluster["address"],
            env=ray_cluster["env"])
    _, err = p.communicate(timeout=600)
    assert p.returncode == 0, err
    version = json.loads((out / "sweep.json").read_text())["orbit_teleop_version"]
    if set(first.values()) == {version}:  # else the sources changed in between (others at work): all run again
        assert f"{len(first)} already done, {VARIANTS - len(first)} to run" in err, err
    resumed = {r["id"]: r for r in read_table(out)}
    reference = {r["id"]: r for r in read_table(cluster_sweep["out"])}
    assert resumed.keys() == reference.keys()
    for vid, r in resumed.items():
        assert without_timing(r) == without_timing(reference[vid]), vid


def test_bench_sweep_times_one_worker_alone_and_two_at_once_on_warm_workers():
    """`bench --sweep`: in the 1-worker passes the held CPU lets one variant run at a time, in the 2-worker passes
    two run at once (both orders of a round), every variant on a worker warmed before the timing; the speedup is
    the median of the rounds' ratios; its local Ray is stopped afterwards."""
    before = sweep_ray_dirs()
    p = cli("bench", "--sweep", "--rounds", "2", "--json")
    out, err = p.communicate(timeout=600)
    assert p.returncode == 0, err
    report = json.loads(out)
    assert report["rounds"] == 2
    assert len(report["wall_1_worker_s_rounds"]) == len(report["wall_2_workers_s_rounds"]) == 2
    assert report["failed"] == 0 and report["workers_started_after_warm_up"] == 0, report
    assert report["max_concurrency_1_worker"] == 1 and report["max_concurrency_2_workers"] == 2, report
    ratios = [a / b for a, b in zip(report["wall_1_worker_s_rounds"], report["wall_2_workers_s_rounds"], strict=True)]
    assert report["sweep_speedup_2_workers_rounds"] == ratios
    assert report["sweep_speedup_2_workers"] == pytest.approx(sum(ratios) / 2, rel=1e-12)
    assert "sweep_speedup_2_workers" in err and report["machine"]["cpu"] in err
    assert not sweep_ray_dirs() - before


@pytest.mark.parametrize("mode", [["--sweep"], []])
def test_bench_refuses_rounds_below_one_naming_it(capsys, mode):
    assert main(["bench", *mode, "--rounds", "0"]) == 2
    assert "--rounds: at least 1, got 0" in capsys.readouterr().err

"""The shipped capsule models, the fitting tool, and the two capsule distance paths the controller relies on."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import trimesh
from scipy.spatial import cKDTree

from app.config.errors import ConfigError
from app.config.fields import read_toml
from app.config.robot import _load_capsules, load_robot_config
from app.model.capsules import CapsuleSet
from app.model.robot_model import RobotModel
from app.tools.capsule_fit import main as capsules_main
from app.tools.capsule_fit.capsule import fit_enclosing, point_segment_distance
from app.tools.capsule_fit.options import FIT_CONFIG, FitOptions, load_fit_config
from app.tools.capsule_fit.pairs import path_bodies, sample_configurations
from app.tools.capsule_fit.robot import fit_configured_capsules

ROBOTS = ["g1", "talos"]
D_S = 0.03  # m, the controller's self-collision margin
MIN_COVERAGE = 0.98
MAX_CAPSULES = 20  # a coarse model: more capsules put pairs permanently near d_s and cost QP rows


@pytest.fixture(scope="module", params=ROBOTS)
def robot(request) -> RobotModel:
    return RobotModel.load(request.param)


def _capsule_set(robot: RobotModel) -> CapsuleSet:
    cfg = robot.config
    return CapsuleSet(robot.model, cfg.capsules, cfg.pairs)


def _inside_any(points: np.ndarray, a: np.ndarray, b: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Per point: how far it is outside the nearest of the capsules (negative inside)."""
    return (point_segment_distance(points, a, b) - radius[None]).min(axis=1)


def test_shipped_capsules_load(robot):
    cfg = robot.config
    caps = _capsule_set(robot)
    assert 10 <= len(cfg.capsules) <= MAX_CAPSULES
    assert len(cfg.pairs) > 0 and len(cfg.adjacent_pairs) > 0
    assert len(set(cfg.capsule_names())) == len(cfg.capsules)
    listed = {frozenset(p) for p in cfg.pairs}
    assert len(listed) == len(cfg.pairs), "a pair is listed twice"
    assert not listed & {frozenset(p) for p in cfg.adjacent_pairs}, "a pair is both listed and adjacent"
    joint = dict(zip(caps.names, caps.joint_ids, strict=True))
    assert all(joint[a] != joint[b] for a, b in cfg.pairs), "a listed pair is on one body"
    for c in cfg.capsules:
        assert 0.01 < c.radius < 0.3
        assert np.linalg.norm(c.p2 - c.p1) < 0.6


def test_body_parts_have_capsules():
    """The links that collide in large reorientations (see the field notes) must all be modelled, and no more:
    one capsule per limb segment, none on the small links inside the hips, shoulders, waist and wrists."""
    capsules = load_robot_config("g1").capsules
    frames = {c.frame for c in capsules}
    for side in ("left", "right"):
        for link in ("hip_yaw_link", "knee_link", "ankle_roll_link", "shoulder_yaw_link", "elbow_link",
                     "wrist_yaw_link"):
            assert f"{side}_{link}" in frames
        for link in ("hip_pitch_link", "hip_roll_link", "shoulder_pitch_link", "shoulder_roll_link",
                     "wrist_roll_link", "wrist_pitch_link"):
            assert f"{side}_{link}" not in frames
    assert {"pelvis", "torso_link", "head_link"} <= frames
    assert not {"waist_yaw_link", "waist_roll_link"} & frames
    assert len(capsules) <= MAX_CAPSULES


def test_listed_pairs_clear_at_q_d(robot):
    """No listed pair is within d_s at the nominal posture (the controller starts there)."""
    caps = _capsule_set(robot)
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, robot.q_d)
    d = caps.distances(*caps.world_segments(data)).d
    worst = int(np.argmin(d))
    assert d[worst] > D_S, f"{caps.pair_names[worst]} is {d[worst]:.4f} m apart at q_d"
    report = read_toml(robot.config.directory / "capsules.toml")["report"]
    assert report["min_distance_at_q_d_m"] == pytest.approx(d[worst], abs=2e-5)


def test_adjacent_pairs_are_neighbours(robot):
    """Unconstrained pairs are in contact by construction: bodies next to each other in the capsule tree that touch
    at q_d or in every sample (or any pair always close); every pair on different bodies is either listed,
    adjacent or recorded as far."""
    cfg = robot.config
    caps = _capsule_set(robot)
    joint = dict(zip(caps.names, caps.joint_ids, strict=True))
    bodies = set(caps.joint_ids.tolist())
    report = read_toml(cfg.directory / "capsules.toml")["report"]
    adjacent = CapsuleSet(robot.model, cfg.capsules, cfg.adjacent_pairs)
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, robot.q_d)
    at_q_d = dict(zip(adjacent.pair_names, adjacent.distances(*adjacent.world_segments(data)).d, strict=True))
    for a, b in cfg.adjacent_pairs:
        entry = report["adjacent"][f"{a}/{b}"]
        neighbours = not path_bodies(robot.model, joint[a], joint[b]) & bodies
        if entry["reason"] == "neighbours":
            assert neighbours and (at_q_d[f"{a}/{b}"] < D_S or entry["max_m"] < D_S), (a, b)
        else:
            assert entry["reason"] == "always close" and entry["max_m"] < report["threshold_m"], (a, b)
    n = len(caps.names)
    same_body = sum(joint[caps.names[i]] == joint[caps.names[j]] for i in range(n) for j in range(i + 1, n))
    assert len(cfg.pairs) + len(cfg.adjacent_pairs) + report["far_pairs"] == n * (n - 1) // 2 - same_body


def test_capsule_tree_neighbours():
    g1 = RobotModel.load("g1")
    m = g1.model
    j = {name: m.frames[m.getFrameId(name)].parentJoint for name in
         ("pelvis", "left_hip_yaw_link", "left_knee_link", "right_hip_yaw_link", "torso_link",
          "left_shoulder_yaw_link", "left_elbow_link")}
    bodies = set(j.values())

    def neighbours(a, b):
        return not path_bodies(m, j[a], j[b]) & bodies

    assert neighbours("pelvis", "left_hip_yaw_link")  # across the skipped hip pitch and roll links
    assert neighbours("pelvis", "torso_link")  # across the waist
    assert neighbours("torso_link", "left_shoulder_yaw_link")
    assert neighbours("left_shoulder_yaw_link", "left_elbow_link")
    assert not neighbours("pelvis", "left_knee_link")
    assert not neighbours("left_hip_yaw_link", "right_hip_yaw_link")  # the pelvis has a capsule
    assert not neighbours("torso_link", "left_elbow_link")


def test_fit_config_errors(tmp_path):
    g1 = RobotModel.load("g1")
    path = tmp_path / "capsule_fit.toml"
    path.write_text('[[capsule]]\nname = "a"\nlink = "pelvis"\nsplit = 3\n')
    with pytest.raises(ConfigError, match="split"):
        load_fit_config(path)
    path.write_text('[[capsule]]\nname = "a"\nlink = "pelvis"\nlinx = []\n')
    with pytest.raises(ConfigError, match="unknown key"):
        load_fit_config(path)
    path.write_text('[[capsule]]\nname = "a"\nlink = "pelvis"\n[[capsule]]\nname = "b"\nlink = "pelvis"\n')
    with pytest.raises(ConfigError, match="two entries"):
        load_fit_config(path)
    options, rng = FitOptions(), np.random.default_rng(0)
    for text, message in (('link = "left_knee_link"\nlinks = ["left_ankle_roll_link"]', "another joint"),
                          ('link = "left_knee_link"\nsweep = ["left_hip_pitch_link"]', "at most 2"),
                          ('link = "no_such_link"', "no link")):
        path.write_text(f'[[capsule]]\nname = "a"\n{text}\n')
        with pytest.raises(ConfigError, match=message):
            fit_configured_capsules(g1, load_fit_config(path), options, rng, parts=[])


def test_recorded_coverage(robot):
    raw = read_toml(robot.config.directory / "capsules.toml")
    assert raw["generated_by"].startswith("orbit-teleop capsules ")
    for c in raw["capsule"]:
        assert c["mesh_coverage"] >= MIN_COVERAGE, c["name"]
    report = raw["report"]
    assert report["min_mesh_coverage"] >= MIN_COVERAGE
    assert report["kept_pairs"] == len(robot.config.pairs)
    assert report["min_distance_at_q_d_m"] > D_S
    for name, entry in report["capsules"].items():
        assert 1.0 <= entry["volume_over_hull"] < 3.5, name  # enclosing, and not bloated


def _world_mesh_vertices(robot: RobotModel, q: np.ndarray) -> dict[str, tuple[int, np.ndarray]]:
    """Visual mesh vertices in the world at q, by link, through Pinocchio's own geometry placements."""
    geom = pin.buildGeomFromUrdf(robot.model, str(robot.urdf_path), pin.GeometryType.VISUAL,
                                 package_dirs=[str(robot.package_dir)])
    gdata = geom.createData()
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    pin.updateGeometryPlacements(robot.model, data, geom, gdata)
    out = {}
    for k, go in enumerate(geom.geometryObjects):
        if not go.meshPath.lower().endswith((".stl", ".dae", ".obj")):
            continue  # primitives (Talos' force-torque sensor cylinders)
        v = np.asarray(trimesh.load(go.meshPath, force="mesh").vertices) * np.asarray(go.meshScale)
        m = gdata.oMg[k]
        out[robot.model.frames[go.parentFrame].name] = (go.parentJoint, v @ m.rotation.T + m.translation)
    return out


def _enclosing_capsules(robot: RobotModel) -> dict[str, list[str]]:
    """Which capsules enclose each link's mesh: those of its own body, and those that sweep it."""
    caps = _capsule_set(robot)
    report = read_toml(robot.config.directory / "capsules.toml")["report"]["capsules"]
    out: dict[str, list[str]] = {}
    for name in caps.names:
        for link in report[name]["parts"] + report[name].get("swept", []):
            out.setdefault(link, []).append(name)
    return out


def test_shipped_capsules_enclose_meshes(robot):
    """Every vertex of every modelled link lies in its capsules, at random postures (swept links too: a wrist
    roll link in its forearm capsule at any roll)."""
    caps = _capsule_set(robot)
    raw = read_toml(robot.config.directory / "capsules.toml")["report"]
    skipped = {link for group in raw["skipped"] for link in group.split("+")}
    enclosing = _enclosing_capsules(robot)
    data = robot.model.createData()
    for q in sample_configurations(robot, 3, np.random.default_rng(7)):
        pin.framesForwardKinematics(robot.model, data, q)
        a, b = caps.world_segments(data)
        for link, (_, vertices) in _world_mesh_vertices(robot, q).items():
            if link in skipped:
                assert link not in enclosing
                continue
            assert link in enclosing, f"{link} has no capsule and is not reported as skipped"
            mine = np.isin(caps.names, enclosing[link])
            out = _inside_any(vertices[::3], a[mine], b[mine], caps.radius[mine])
            assert out.max() <= 1e-6, f"{link}: a vertex is {out.max():.4f} m outside its capsules"


def test_fit_run_encloses_vertices(tmp_path):
    """A quick run of the whole command (few samples) writes a loadable file whose capsules hold the meshes."""
    out = tmp_path / "capsules.toml"
    assert capsules_main(["g1", "--samples", "40", "--seed", "3", "--out", str(out)]) == 0
    capsules, pairs, adjacent = _load_capsules(out)
    g1 = RobotModel.load("g1")
    groups = load_fit_config(g1.config.directory / FIT_CONFIG)
    assert [c.name for c in capsules] == [g.name for g in groups]  # no split configured on G1
    assert pairs and adjacent
    caps = CapsuleSet(g1.model, capsules, pairs)
    data = g1.model.createData()
    pin.framesForwardKinematics(g1.model, data, g1.q_d)
    a, b = caps.world_segments(data)
    meshes = _world_mesh_vertices(g1, g1.q_d)
    for link, capsule in (("left_knee_link", "left_shin"), ("torso_link", "torso"), ("head_link", "head"),
                          ("right_rubber_hand", "right_hand"), ("pelvis", "pelvis"),
                          ("left_wrist_roll_link", "left_forearm"), ("right_hip_roll_link", "right_thigh")):
        _, vertices = meshes[link]
        mine = np.array(caps.names) == capsule
        out = _inside_any(vertices, a[mine], b[mine], caps.radius[mine])
        assert out.max() <= 1e-6, link
        far = vertices[np.argmax(np.linalg.norm(vertices - vertices.mean(axis=0), axis=1))]
        assert _inside_any(far[None], a[mine], b[mine], caps.radius[mine])[0] <= 1e-6


def test_fit_enclosing_is_tight_on_a_cylinder():
    """A capsule around a capsule-shaped cloud is that capsule (no bloat from the search)."""
    mesh = trimesh.creation.capsule(height=0.3, radius=0.05, count=[32, 32])
    rot = trimesh.transformations.rotation_matrix(0.7, [1.0, 2.0, 0.5])
    mesh.apply_transform(rot)
    cap = fit_enclosing(np.asarray(mesh.vertices))
    assert cap.radius == pytest.approx(0.05, abs=1e-3)
    assert cap.length == pytest.approx(0.3, abs=5e-3)
    assert cap.outside(np.asarray(mesh.vertices)).max() <= 1e-9


def _capsule_surface(a: np.ndarray, b: np.ndarray, r: float, n: int, rng: np.random.Generator) -> np.ndarray:
    """Points spread uniformly (by area) on the surface of the capsule a-b of radius r."""
    axis = b - a
    length = float(np.linalg.norm(axis))
    u = axis / length
    helper = np.array([1.0, 0.0, 0.0]) if abs(u[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    w1 = np.cross(u, helper)
    w1 /= np.linalg.norm(w1)
    w2 = np.cross(u, w1)
    n_cyl = int(n * length / (length + 2.0 * r))
    theta = rng.uniform(0.0, 2.0 * np.pi, n_cyl)
    t = rng.uniform(0.0, length, n_cyl)
    cyl = a + t[:, None] * u + r * (np.cos(theta)[:, None] * w1 + np.sin(theta)[:, None] * w2)
    dirs = rng.normal(size=(n - n_cyl, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    ends = np.where((dirs @ u)[:, None] > 0.0, b, a) + r * dirs
    return np.vstack([cyl, ends])


@pytest.mark.parametrize("name", ROBOTS)
def test_distances_agree_with_coal_and_brute_force(name):
    robot = RobotModel.load(name)
    caps = _capsule_set(robot)
    rng = np.random.default_rng(11)
    data = robot.model.createData()
    n_surface = 8000  # about 0.5 mm resolution on these capsules
    for q in sample_configurations(robot, 4, rng):
        pin.framesForwardKinematics(robot.model, data, q)
        a, b = caps.world_segments(data)
        res = caps.distances(a, b)
        coal_d = caps.compute_distances(data)
        coal_p_i, coal_p_j, _ = caps.witness(np.arange(len(caps.pairs)))
        for k in range(len(caps.pairs)):
            d, p_i, p_j = coal_d[k], coal_p_i[k], coal_p_j[k]
            assert res.d[k] == pytest.approx(d, abs=1e-7), caps.pair_names[k]
            if d > 1e-6:
                assert np.linalg.norm(res.p_j[k] - res.p_i[k]) == pytest.approx(d, abs=1e-7)
                assert np.linalg.norm(p_j - p_i) == pytest.approx(d, abs=1e-7)
        separated = np.flatnonzero(res.d > 0.0)
        for k in separated[np.argsort(res.d[separated])[:6]]:  # the closest separated pairs
            i, j = caps.pairs[k]
            si = _capsule_surface(a[i], b[i], caps.radius[i], n_surface, rng)
            sj = _capsule_surface(a[j], b[j], caps.radius[j], n_surface, rng)
            brute = float(cKDTree(sj).query(si)[0].min())
            assert res.d[k] <= brute + 1e-9, caps.pair_names[k]  # surface points can only be farther apart
            assert brute - res.d[k] < 1e-3, caps.pair_names[k]  # ... by no more than the sampling resolution

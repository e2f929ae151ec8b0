"""The robot in MuJoCo, from the same URDF as the Pinocchio model: free base, zero gravity, rotor inertias.

The URDF's own geometry is dropped; each link gets the decimated visual meshes the browser draws
(`app.model.meshes`), which only the head camera sees: contacts are disabled, since the controller keeps the
capsules apart and physics is asked for the dynamics of the articulated body alone. Locked joints of a reduced
model are removed, which welds their links at 0 as Pinocchio's `buildReducedModel` does.

The world around it, when `board` is given: the visual-servoing board (a grey plate with 4 coloured discs centred
on the feature points) and an occluder that tests can move in front of a marker.

`MujocoState` is the one place where state changes convention between the two libraries:
Pinocchio `q = [p, quat xyzw, joints]`, `v = [v_lin LOCAL, w LOCAL, qdot]`; MuJoCo `qpos = [p, quat wxyz, joints]`,
`qvel = [v_lin WORLD, w LOCAL, qdot]`, joints in MuJoCo's own order.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import mujoco
import numpy as np
import pinocchio as pin

from app.config.errors import ConfigError
from app.model.frames import wxyz_from_xyzw, xyzw_from_wxyz
from app.model.meshes import visual_meshes
from app.model.robot_model import RobotModel

MARKER_RGBA = np.array([[1.0, 0.0, 0.0, 1.0], [0.0, 1.0, 0.0, 1.0], [0.0, 0.0, 1.0, 1.0], [1.0, 1.0, 0.0, 1.0]])
MARKER_NAMES = ("red", "green", "blue", "yellow")
PLATE_GREY = 0.5
HEAD_CAMERA = "head_camera"
OCCLUDER = "occluder"


@dataclass(frozen=True)
class BoardScene:
    """The board as the camera renders it: feature points (4 x 3, world) on a plate facing the start camera."""

    corners: np.ndarray
    rotation: np.ndarray  # plate frame in the world: z toward the board's back (the start camera's optical axis)
    marker_radius: float
    plate_margin: float  # plate extends this far beyond the feature points, so each disc lies on grey


def build_model(robot: RobotModel, physics_dt: float = 1e-3, board: BoardScene | None = None,
                meshes: bool = True, max_faces: int = 1500) -> mujoco.MjModel:
    """The robot's MuJoCo model; `meshes` (and the camera) for rendering, `board` for the world it looks at."""
    cfg = robot.config
    spec = mujoco.MjSpec.from_string(_urdf_without_geometry(robot.urdf_path.read_text()))
    spec.option.gravity = [0.0, 0.0, 0.0]
    spec.option.timestep = physics_dt
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_RK4
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    root = spec.worldbody.first_body()
    root.add_freejoint()
    for name in cfg.locked_joints:
        spec.delete(spec.joint(name))
    joint_names = {j.name for j in spec.joints if j.name}
    for name in cfg.dynamics.armature:
        if name not in joint_names:
            raise ConfigError(f"dynamics.armature_kgm2_by_joint.{name}", "no such joint in the model",
                              str(cfg.directory))
    for joint in spec.joints:
        if joint.type == mujoco.mjtJoint.mjJNT_HINGE or joint.type == mujoco.mjtJoint.mjJNT_SLIDE:
            joint.armature = cfg.dynamics.armature.get(joint.name, cfg.dynamics.default_armature)
            joint.limited = mujoco.mjtLimited.mjLIMITED_FALSE  # the controller keeps the limits; no stop forces
            joint.damping = np.zeros(3)
            joint.frictionloss = 0.0
    model = robot.model
    for k, mesh in enumerate(visual_meshes(robot, max_faces) if meshes else ()):
        link = model.frames[mesh.parent_frame]
        body = spec.body(link.name)
        if body is None:
            raise ConfigError("urdf", f"link {link.name!r} of mesh {mesh.name!r} has no MuJoCo body")
        placement = link.placement.inverse() * mesh.placement  # joint frame -> link (body) frame
        m = spec.add_mesh(name=f"mesh{k}")
        m.uservert = mesh.vertices.astype(np.float32).ravel()
        m.userface = mesh.faces.astype(np.int32).ravel()
        g = body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=m.name, pos=placement.translation,
                          quat=wxyz_from_xyzw(pin.Quaternion(placement.rotation).coeffs()))
        g.rgba = np.clip(mesh.rgba, 0.15, 1.0)
        g.contype = g.conaffinity = 0
        g.mass = 0.0  # the URDF's inertials only
    _add_camera(spec, robot)
    if board is not None:
        _add_board(spec, board)
    spec.visual.global_.offwidth = max(cfg.camera.width_px, 640)
    spec.visual.global_.offheight = max(cfg.camera.height_px, 480)
    spec.visual.quality.shadowsize = 0
    spec.visual.headlight.ambient = [0.4, 0.4, 0.4]
    spec.visual.headlight.diffuse = [0.5, 0.5, 0.5]
    return spec.compile()


def _urdf_without_geometry(text: str) -> str:
    root = ET.fromstring(text)
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for element in link.findall(tag):
                link.remove(element)
    mujoco_element = ET.SubElement(root, "mujoco")
    ET.SubElement(mujoco_element, "compiler", fusestatic="false", balanceinertia="false", discardvisual="false")
    return ET.tostring(root, encoding="unicode")


def _add_camera(spec, robot: RobotModel) -> None:
    """MuJoCo's camera looks along -z with y up; the optical frame along +z with y down: turned by pi about x."""
    cam = robot.config.camera
    body = spec.body(cam.parent_frame)
    if body is None:
        raise ConfigError("camera.parent_frame", f"{cam.parent_frame!r} is not a link, so MuJoCo has no body for it",
                          str(robot.config.directory))
    R = cam.rotation @ np.diag([1.0, -1.0, -1.0])
    body.add_camera(name=HEAD_CAMERA, pos=cam.translation, quat=wxyz_from_xyzw(pin.Quaternion(R).coeffs()),
                    fovy=float(np.degrees(cam.vertical_fov)))


def _add_board(spec, board: BoardScene) -> None:
    center = board.corners.mean(axis=0)
    half = 0.5 * np.linalg.norm(board.corners[1] - board.corners[0]) + board.plate_margin
    quat = wxyz_from_xyzw(pin.Quaternion(board.rotation).coeffs())
    thickness = 0.005
    plate = spec.worldbody.add_body(name="board", pos=center + board.rotation[:, 2] * thickness, quat=quat)
    g = plate.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[half, half, thickness])
    g.rgba = [PLATE_GREY, PLATE_GREY, PLATE_GREY, 1.0]
    _unlit(spec, g, "plate")
    for i, (corner, rgba) in enumerate(zip(board.corners, MARKER_RGBA, strict=True)):
        local = board.rotation.T @ (corner - center)
        m = plate.add_geom(name=f"marker_{MARKER_NAMES[i]}", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                           size=[board.marker_radius, 0.001, 0.0], pos=[local[0], local[1], -thickness - 0.001])
        m.rgba = rgba
        _unlit(spec, m, f"marker{i}")
    occluder = spec.worldbody.add_body(name=OCCLUDER, mocap=True, pos=parked_occluder(board), quat=quat)
    o = occluder.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[2.5 * board.marker_radius, 0.002, 0.0])
    o.rgba = [0.3, 0.3, 0.3, 1.0]


def parked_occluder(board: BoardScene) -> np.ndarray:
    """Where the occluder waits when it hides nothing: behind the plate (far away would stretch the model's extent,
    and with it the renderer's near clipping plane)."""
    return board.corners.mean(axis=0) + 0.2 * board.rotation[:, 2]


def occluder_in_front_of(board: BoardScene, marker: int, distance: float = 0.1) -> np.ndarray:
    return board.corners[marker] - distance * board.rotation[:, 2]


def _unlit(spec, geom, name: str) -> None:
    """Emission 1: the colour does not depend on the light, so the detector can rely on pure hues."""
    material = spec.add_material(name=f"unlit_{name}")
    material.emission = 1.0
    material.specular = 0.0
    material.shininess = 0.0
    material.reflectance = 0.0
    material.rgba = geom.rgba
    geom.material = material.name


class MujocoState:
    """Index maps and conversions between Pinocchio's `(q, v)` and MuJoCo's `(qpos, qvel)` for the same robot."""

    def __init__(self, robot: RobotModel, model: mujoco.MjModel):
        self.nq, self.nv = robot.nq, robot.nv
        addr_q, addr_v = [], []
        for name in robot.joint_names:
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid < 0:
                raise ConfigError("urdf", f"joint {name!r} is missing from the MuJoCo model")
            addr_q.append(model.jnt_qposadr[jid])
            addr_v.append(model.jnt_dofadr[jid])
        self.qpos_joints = np.array(addr_q)
        self.qvel_joints = np.array(addr_v)
        if model.nv != robot.nv:
            raise ConfigError("urdf", f"MuJoCo has {model.nv} dofs, Pinocchio {robot.nv}")

    def to_mujoco(self, q: np.ndarray, v: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        R = pin.Quaternion(q[3:7]).matrix()
        qpos[:3] = q[:3]
        qpos[3:7] = wxyz_from_xyzw(q[3:7])
        qpos[self.qpos_joints] = q[7:]
        qvel[:3] = R @ v[:3]
        qvel[3:6] = v[3:6]
        qvel[self.qvel_joints] = v[6:]

    def from_mujoco(self, qpos: np.ndarray, qvel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q = np.empty(self.nq)
        v = np.empty(self.nv)
        q[:3] = qpos[:3]
        xyzw = xyzw_from_wxyz(qpos[3:7])
        q[3:7] = xyzw / np.linalg.norm(xyzw)
        q[7:] = qpos[self.qpos_joints]
        R = pin.Quaternion(q[3:7]).matrix()
        v[:3] = R.T @ qvel[:3]
        v[3:6] = qvel[3:6]
        v[6:] = qvel[self.qvel_joints]
        return q, v

    def joint_vector_to_mujoco(self, x: np.ndarray, out: np.ndarray) -> None:
        """A per-joint quantity (torques, gains) into MuJoCo's dof order (the base dofs untouched)."""
        out[self.qvel_joints] = x

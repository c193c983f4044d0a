"""Batch forward kinematics and damped-least-squares IK for Pepper's arms and head.

Chain parameters (joint origins, axes, limits) are read from our own ``pepper.urdf``, so the
URDF is the only place the robot's geometry is written down. All poses are in the ``torso``
frame unless a function says otherwise.
"""

from __future__ import annotations

import hashlib
import math
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass, replace
from functools import cache, cached_property, lru_cache
from pathlib import Path
from typing import Literal

import numpy as np

from server.robot.robot_model import URDF_MODEL, RobotModel

URDF_PATH = Path(__file__).parent / "assets" / "pepper.urdf"

Arm = Literal["left", "right"]
ARMS: tuple[Arm, Arm] = ("left", "right")
ARM_JOINTS = ("ShoulderPitch", "ShoulderRoll", "ElbowYaw", "ElbowRoll", "WristYaw")
TORSO_HEIGHT = 0.820  # torso frame above the floor at zero leg posture (PEPPER.md)


# NAOqi's rest posture: arms hanging beside the body (left arm; mirror_arm gives the right one).
LEFT_REST = np.array([1.56, 0.14, -1.22, -0.52, -0.86])


def mirror_arm(q: np.ndarray) -> np.ndarray:
    """Left-arm joint angles ``(..., 5)`` → the mirror-image right-arm angles (and back)."""
    return np.asarray(q) * np.array([1.0, -1.0, -1.0, -1.0, -1.0])


def rest_posture(arm: Arm) -> np.ndarray:
    return LEFT_REST.copy() if arm == "left" else mirror_arm(LEFT_REST)


def arm_joint_names(arm: Arm) -> list[str]:
    """NAOqi joint names of one arm, in the trajectory order of the thesis."""
    prefix = "L" if arm == "left" else "R"
    return [prefix + name for name in ARM_JOINTS]


def grasp_frame(arm: Arm) -> str:
    return "l_gripper" if arm == "left" else "r_gripper"


CAMERA_OPTICAL_FRAME = "CameraBottom_optical_frame"


def rpy_to_matrix(rpy: np.ndarray) -> np.ndarray:
    """URDF fixed-axis roll/pitch/yaw ``(3,)`` → rotation ``(3,3)``: ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


@dataclass(frozen=True)
class ChainJoint:
    name: str
    origin_xyz: np.ndarray  # (3,)
    origin_rot: np.ndarray  # (3,3)
    axis: int | None  # 0/1/2 for a revolute joint about x/y/z; None for a fixed joint
    lower: float
    upper: float
    velocity: float

    @cached_property
    def rotates(self) -> bool:
        """Whether the joint's origin turns the frame (FK skips the mixing where it does not: asked
        once per joint, not once per FK call)."""
        return not np.allclose(self.origin_rot, np.eye(3))

    @cached_property
    def as_floats(self) -> tuple[tuple[float, ...], tuple[tuple[float, ...], ...] | None]:
        """The origin's shift and (when it turns the frame) rotation as Python floats, for the
        one-configuration FK, where numpy's per-call overhead would cost more than the arithmetic."""
        rot = tuple(tuple(float(v) for v in row) for row in self.origin_rot) if self.rotates else None
        return tuple(float(v) for v in self.origin_xyz), rot


@dataclass(frozen=True)
class Chain:
    """A serial chain from ``torso`` to one frame; ``joints`` include fixed ones."""

    tip: str
    joints: tuple[ChainJoint, ...]
    offsets: tuple[float, ...] = ()  # per revolute joint: true angle = reported + offset (none: zero)

    @property
    def revolute(self) -> tuple[ChainJoint, ...]:
        return tuple(j for j in self.joints if j.axis is not None)

    # Built once per chain, read-only: predict asks for an arm's limits a few times per call.
    @cached_property
    def lower(self) -> np.ndarray:
        return _read_only(np.array([j.lower for j in self.revolute]))

    @cached_property
    def upper(self) -> np.ndarray:
        return _read_only(np.array([j.upper for j in self.revolute]))


def _read_only(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


def _required(el: ET.Element, child: str, attribute: str) -> str:
    """``el``'s ``<child attribute=…>`` value; ValueError naming the joint and what it lacks."""
    found = el.find(child)
    value = None if found is None else found.get(attribute)
    if value is None:
        raise ValueError(f"URDF joint {el.get('name')!r}: no <{child} {attribute}=…>")
    return value


def as_arm(name: str) -> Arm:
    """``name`` as an Arm; ValueError for anything but left or right."""
    if name == "left":
        return "left"
    if name == "right":
        return "right"
    raise ValueError(f"no arm named {name!r}: left or right")


def _parse_joint(el: ET.Element) -> tuple[str, str, ChainJoint]:
    origin = el.find("origin")
    xyz = np.array([float(v) for v in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()])
    rpy = np.array([float(v) for v in (origin.get("rpy", "0 0 0") if origin is not None else "0 0 0").split()])
    axis_index = None
    lower = upper = velocity = 0.0
    if el.get("type") == "revolute":
        axis = np.array([float(v) for v in _required(el, "axis", "xyz").split()])
        (nonzero,) = np.nonzero(axis)
        if len(nonzero) != 1 or axis[nonzero[0]] != 1.0:
            raise ValueError(f"joint {el.get('name')}: only unit x/y/z axes are supported, got {axis}")
        axis_index = int(nonzero[0])
        lower, upper, velocity = (float(_required(el, "limit", k)) for k in ("lower", "upper", "velocity"))
    joint = ChainJoint(el.get("name", ""), xyz, rpy_to_matrix(rpy), axis_index, lower, upper, velocity)
    return _required(el, "parent", "link"), _required(el, "child", "link"), joint


# Which URDF joint carries each deviation: a length delta moves the joint at the link's far end
# along the link (its origin's x), the camera mount turns the camera frame's fixed joint.
_LENGTH_JOINTS = {"upper_arm": "ElbowYaw", "forearm": "WristYaw"}
_CAMERA_MOUNT_JOINT = "CameraBottomFixed"


def _deviated_joints(robot: RobotModel) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Joint name → (origin xyz delta ``(3,)``, extra rotation ``(3,3)`` after the origin's)."""
    changed: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for arm, prefix in (("left", "L"), ("right", "R")):
        for link, delta in zip(_LENGTH_JOINTS, robot.link_deltas(arm), strict=True):  # type: ignore[arg-type]
            changed[prefix + _LENGTH_JOINTS[link]] = (np.array([delta, 0.0, 0.0]), np.eye(3))
    changed[_CAMERA_MOUNT_JOINT] = (np.zeros(3), rpy_to_matrix(robot.camera_mount_rpy))
    return changed


@cache
def _urdf_joints(urdf_path: Path) -> dict[str, tuple[str, ChainJoint]]:
    """Child link → (parent link, joint) for every joint of the URDF."""
    by_child = {}
    for el in ET.parse(urdf_path).getroot().iter("joint"):
        parent, child, joint = _parse_joint(el)
        by_child[child] = (parent, joint)
    return by_child


def build_chain(tip: str, robot: RobotModel = URDF_MODEL) -> Chain:
    """The chain of joints from the URDF's root (``torso``) to the link ``tip``, of ``robot``: its
    link lengths, camera mount and encoder offsets (the URDF's own with ``URDF_MODEL``). Uncached:
    for a fit that tries many robots; ``load_chain`` keeps the few a process serves."""
    by_child = _urdf_joints(URDF_PATH)
    deviated = _deviated_joints(robot)
    offsets = robot.as_dict()
    joints = []
    link = tip
    while link in by_child:
        link, joint = by_child[link]
        if joint.name in deviated:
            shift, turn = deviated[joint.name]
            joint = replace(joint, origin_xyz=joint.origin_xyz + shift, origin_rot=joint.origin_rot @ turn)
        joints.append(joint)
    if link != "torso":
        raise ValueError(f"{tip} does not hang from torso in {URDF_PATH}")
    ordered = tuple(reversed(joints))
    revolute_offsets = tuple(offsets.get(j.name, 0.0) for j in ordered if j.axis is not None)
    return Chain(tip, ordered, revolute_offsets if any(revolute_offsets) else ())


load_chain = lru_cache(maxsize=64)(build_chain)


@cache
def robot_urdf(robot: RobotModel = URDF_MODEL) -> Path:
    """A URDF file of ``robot``'s geometry (link lengths and camera mount; encoder offsets are the
    caller's, at the joints' interface), for pybullet and viser. ``URDF_PATH`` itself for the URDF."""
    if robot.is_urdf:
        return URDF_PATH
    tree = ET.parse(URDF_PATH)
    deviated = _deviated_joints(robot)
    for el in tree.getroot().iter("joint"):
        if el.get("name") not in deviated:
            continue
        shift, turn = deviated[el.get("name", "")]
        origin = el.find("origin")
        if origin is None:
            origin = ET.SubElement(el, "origin")
        xyz = np.array([float(v) for v in origin.get("xyz", "0 0 0").split()]) + shift
        rot = rpy_to_matrix(np.array([float(v) for v in origin.get("rpy", "0 0 0").split()])) @ turn
        origin.set("xyz", " ".join(repr(float(v)) for v in xyz))
        origin.set("rpy", " ".join(repr(float(v)) for v in matrix_to_rpy(rot)))
    key = hashlib.sha256(repr(robot.deviations).encode()).hexdigest()[:16]
    path = Path(tempfile.gettempdir()) / f"teachbench-pepper-{key}.urdf"
    partial = path.with_suffix(f".{id(tree)}.tmp")
    tree.write(partial)
    partial.replace(path)  # atomic: another process may be loading the same robot
    return path


def matrix_to_rpy(rot: np.ndarray) -> np.ndarray:
    """Rotation ``(3,3)`` → URDF roll/pitch/yaw ``(3,)`` (the inverse of ``rpy_to_matrix``)."""
    pitch = np.arcsin(-np.clip(rot[2, 0], -1.0, 1.0))
    return np.array([np.arctan2(rot[2, 1], rot[2, 2]), pitch, np.arctan2(rot[1, 0], rot[0, 0])])


def arm_chain(arm: Arm, robot: RobotModel = URDF_MODEL) -> Chain:
    return load_chain(grasp_frame(arm), robot)


def head_chain(robot: RobotModel = URDF_MODEL) -> Chain:
    """Torso → mouth camera optical frame; revolute joints in the order HeadYaw, HeadPitch."""
    return load_chain(CAMERA_OPTICAL_FRAME, robot)


_FK_CHUNK = 1 << 14  # configurations per pass: keeps the working arrays in cache


def chain_fk(chain: Chain, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward kinematics of a chain for a batch of configurations.

    q: ``(N, n_revolute)`` joint angles in the chain's order.
    Returns positions ``(N,3)`` and rotations ``(N,3,3)`` of the tip in the torso frame.
    """
    q = np.asarray(q, dtype=np.float64)
    if len(q) == 1:  # one configuration (a predict's): Python floats beat numpy's per-call cost on 3-vectors
        tip, cols, _, _ = chain_floats(chain, q[0])
        return np.array([tip]), np.array(cols).T[None]
    if chain.offsets:
        q = q + np.array(chain.offsets)
    pos = np.empty((q.shape[0], 3))
    rot = np.empty((q.shape[0], 3, 3))
    for start in range(0, q.shape[0], _FK_CHUNK):
        stop = start + _FK_CHUNK
        pos[start:stop], rot[start:stop] = _chain_fk_chunk(chain, q[start:stop])
    return pos, rot


def _chain_fk_chunk(chain: Chain, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    # The rotation is kept as three column vectors, each (3, n): a revolute joint about a
    # principal axis then only mixes two columns, far fewer flops than stacked 4x4 products.
    n = q.shape[0]
    cols: list[np.ndarray] = [np.zeros((3, n)) for _ in range(3)]
    for i in range(3):
        cols[i][i] = 1.0
    pos = np.zeros((3, n))
    angles = q.T
    k = 0
    for joint in chain.joints:
        for i in range(3):
            if joint.origin_xyz[i] != 0.0:
                pos += cols[i] * joint.origin_xyz[i]
        if joint.rotates:
            r = joint.origin_rot
            terms = [[cols[i] * r[i, j] for i in range(3) if r[i, j] != 0.0] for j in range(3)]
            cols = [sum(column[1:], column[0]) for column in terms]
        if joint.axis is not None:
            c, s = np.cos(angles[k]), np.sin(angles[k])
            a, b = [(1, 2), (2, 0), (0, 1)][joint.axis]
            cols[a], cols[b] = c * cols[a] + s * cols[b], c * cols[b] - s * cols[a]
            k += 1
    return pos.T, np.stack(cols, axis=-1).transpose(1, 0, 2)


def chain_jacobian(
    pos: list[float], cols: list[list[float]], axes: list[list[float]], origins: list[list[float]]
) -> np.ndarray:
    """The analytic Jacobians ``(3, 3, n_revolute)`` of the tip's position and of its x and z axes
    (``[0]``, ``[1]``, ``[2]``) with respect to the joint angles, at the configuration that
    ``chain_floats(chain, q)`` gave these for: what the IK asks every step, from the FK it has."""
    k = len(axes)
    p0, p1, p2 = pos
    # A turn about the world axis w through o moves a point p by w × (p − o), a direction v by w × v.
    # One flat list makes one array: numpy finding a nested list's shape costs more than the sums.
    flat: list[float] = []
    for moved in ([(p0 - o0, p1 - o1, p2 - o2) for o0, o1, o2 in origins], [cols[0]] * k, [cols[2]] * k):
        for (w0, w1, w2), (v0, v1, v2) in zip(axes, moved, strict=True):
            flat += (w1 * v2 - w2 * v1, w2 * v0 - w0 * v2, w0 * v1 - w1 * v0)
    return np.array(flat).reshape(3, k, 3).transpose(0, 2, 1)


def chain_floats(
    chain: Chain, q: np.ndarray
) -> tuple[list[float], list[list[float]], list[list[float]], list[list[float]]]:
    """One configuration ``q`` ``(n_revolute,)`` in Python floats: on 3-vectors numpy's per-call
    cost is most of the work, and ``_chain_fk_chunk`` on one configuration takes several times as
    long. The tip's position ``[3]``, its rotation's columns ``[3][3]``, and each revolute joint's
    world axis and origin ``[n_revolute][3]``."""
    angles = np.asarray(q, float).tolist()  # iterating the array would make a numpy scalar of each
    if chain.offsets:
        angles = [a + o for a, o in zip(angles, chain.offsets, strict=True)]
    # The frame's axes (its rotation's columns x, y, z) and origin p, each component a local: the
    # same sums in the same order as lists of three would give, at a quarter of the time.
    x0, x1, x2, y0, y1, y2, z0, z1, z2 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    p0 = p1 = p2 = 0.0
    axes, origins = [], []
    k = 0
    for joint in chain.joints:
        (sx, sy, sz), turn = joint.as_floats
        p0, p1, p2 = (
            p0 + x0 * sx + y0 * sy + z0 * sz,
            p1 + x1 * sx + y1 * sy + z1 * sz,
            p2 + x2 * sx + y2 * sy + z2 * sz,
        )
        if turn is not None:  # the axes times the origin's rotation
            (a, b, c), (d, e, f), (g, h, i) = turn
            x0, x1, x2, y0, y1, y2, z0, z1, z2 = (
                x0 * a + y0 * d + z0 * g,
                x1 * a + y1 * d + z1 * g,
                x2 * a + y2 * d + z2 * g,
                x0 * b + y0 * e + z0 * h,
                x1 * b + y1 * e + z1 * h,
                x2 * b + y2 * e + z2 * h,
                x0 * c + y0 * f + z0 * i,
                x1 * c + y1 * f + z1 * i,
                x2 * c + y2 * f + z2 * i,
            )
        if joint.axis is not None:  # a turn about one axis mixes the other two
            cos, sin = math.cos(angles[k]), math.sin(angles[k])
            k += 1
            if joint.axis == 0:
                y0, y1, y2, z0, z1, z2 = (
                    *(cos * y0 + sin * z0, cos * y1 + sin * z1, cos * y2 + sin * z2),
                    *(cos * z0 - sin * y0, cos * z1 - sin * y1, cos * z2 - sin * y2),
                )
                axes.append([x0, x1, x2])
            elif joint.axis == 1:
                z0, z1, z2, x0, x1, x2 = (
                    *(cos * z0 + sin * x0, cos * z1 + sin * x1, cos * z2 + sin * x2),
                    *(cos * x0 - sin * z0, cos * x1 - sin * z1, cos * x2 - sin * z2),
                )
                axes.append([y0, y1, y2])
            else:
                x0, x1, x2, y0, y1, y2 = (
                    *(cos * x0 + sin * y0, cos * x1 + sin * y1, cos * x2 + sin * y2),
                    *(cos * y0 - sin * x0, cos * y1 - sin * x1, cos * y2 - sin * x2),
                )
                axes.append([z0, z1, z2])
            origins.append([p0, p1, p2])
    return [p0, p1, p2], [[x0, x1, x2], [y0, y1, y2], [z0, z1, z2]], axes, origins


def arm_fk(arm: Arm, q: np.ndarray, robot: RobotModel = URDF_MODEL) -> tuple[np.ndarray, np.ndarray]:
    """Grasp-point positions ``(N,3)`` and poses ``(N,4,4)`` in the torso frame for reported joint
    angles ``q`` ``(N,5)`` of ``robot``."""
    pos, rot = chain_fk(arm_chain(arm, robot), q)
    poses = np.zeros((len(pos), 4, 4))
    poses[:, :3, :3] = rot
    poses[:, :3, 3] = pos
    poses[:, 3, 3] = 1.0
    return pos, poses


def arm_limits(arm: Arm) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper joint limits ``(5,)`` of one arm."""
    chain = arm_chain(arm)
    return chain.lower, chain.upper


def head_limits() -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper limits ``(2,)`` in the order (HeadPitch, HeadYaw)."""
    chain = head_chain()
    return chain.lower[::-1], chain.upper[::-1]


@dataclass(frozen=True)
class IKResult:
    q: np.ndarray  # (5,)
    success: bool
    position_error: float  # metres
    approach_error: float  # radians between the hand's x axis and the wanted approach
    reason: str


def _pseudo_inverse(jac: np.ndarray, jjt: np.ndarray) -> np.ndarray:
    """``(5,3)`` the pseudo-inverse of a position Jacobian ``jac`` ``(3,5)`` (``jjt`` = J Jᵀ), as
    ``np.linalg.pinv(jac, rcond=1e-6)`` gives it: Jᵀ (J Jᵀ)⁻¹ while J is well conditioned (det /
    trace³ bounds its smallest squared singular value over its largest from below), the SVD's
    answer near a singularity."""
    trace = float(jjt[0, 0] + jjt[1, 1] + jjt[2, 2])  # np.trace's dispatch costs more than the sum
    inverse, det = _inverse3(jjt)
    if trace > 0.0 and det >= 1e-12 * trace**3:
        return jac.T @ inverse
    return np.linalg.pinv(jac, rcond=1e-6)


def _inverse3(m: np.ndarray) -> tuple[np.ndarray, float]:
    """The inverse ``(3,3)`` of a 3×3 matrix ``m`` (all nan when it is singular) and its
    determinant, by cofactors. The grasp IK needs two every step: numpy's ``inv`` and ``solve``
    spend some 10 µs a call on their general machinery."""
    (a, b, c), (d, e, f), (g, h, i) = m.tolist()
    cofactors = (e * i - f * h, f * g - d * i, d * h - e * g)
    det = a * cofactors[0] + b * cofactors[1] + c * cofactors[2]
    adjugate = [
        [cofactors[0], c * h - b * i, b * f - c * e],
        [cofactors[1], a * i - c * g, c * d - a * f],
        [cofactors[2], b * g - a * h, a * e - b * d],
    ]
    if det == 0.0:
        return np.full((3, 3), np.nan), det
    return np.array(adjugate) / det, det


def _position_step(jac: np.ndarray, jjt: np.ndarray, error: np.ndarray, damping: np.ndarray) -> np.ndarray:
    """``(5,)`` the damped least-squares joint step toward a position ``error`` ``(3,)`` for the
    position Jacobian ``jac`` ``(3,5)`` (``jjt`` = J Jᵀ); ``damping`` ``(3,3)`` is λ² I."""
    return jac.T @ (_inverse3(jjt + damping)[0] @ error)


_EYE5 = _read_only(np.eye(5))
ROLL_WEIGHT = 0.3  # the wrist roll's weight in the grasp IK's orientation task, against the approach's 1
POLISH_ITERATIONS = 30  # position-only steps at the end of a grasp IK solve
SETTLED_STEP_RAD = 1e-8  # a joint step this small moves the grasp point by nanometres
SETTLED_POSITION_M = 1e-9  # a grasp point this close to its target has nothing left to polish
ORIENTED_STEP_RAD = 1e-5  # the orientation task's steps this small turn the hand by a thousandth of a degree


def solve_grasp_ik(
    arm: Arm,
    target: np.ndarray,
    approach: np.ndarray,
    roll_ref: np.ndarray,
    seed: np.ndarray,
    *,
    position_tol: float = 1e-3,
    approach_tol: float = 0.35,
    damping: float = 0.02,
    max_iter: int = 300,
    robot: RobotModel = URDF_MODEL,
) -> IKResult:
    """Grasp IK: reach ``target`` ``(3,)`` (torso frame) with the hand's x axis along ``approach``.

    Task-priority damped least squares: the position is the primary task; the orientation (approach
    direction first, wrist roll toward ``roll_ref``) is solved in the null space of the position
    task, so the hand reaches the point exactly when it can and orients itself as well as the five
    joints allow. Each step is clipped to the joint limits. Starting from ``seed`` ``(5,)`` makes
    solutions vary continuously between neighbouring targets. Angles are as ``robot``'s encoders
    report them.
    """
    chain = arm_chain(arm, robot)
    # The goal and the wanted axes (3-vectors) and the joint limits (5) as Python floats too: with
    # the FK's lists, a pass compares and subtracts them without a numpy call each.
    approach_floats = (np.asarray(approach, float) / np.linalg.norm(approach)).tolist()
    roll_floats = (np.asarray(roll_ref, float) / np.linalg.norm(roll_ref)).tolist()
    target_floats = np.asarray(target, float).tolist()
    lower, upper = arm_limits(arm)
    lower_floats, upper_floats = lower.tolist(), upper.tolist()
    q = np.clip(np.asarray(seed, float), lower, upper)
    damp_p, damp_o = damping**2 * np.eye(3), damping**2 * np.eye(5)
    orienting = True  # until the orientation task settles or only the polishing iterations are left
    settled = False
    # Each pass begins with the FK at q, so the last one's is the answer's: the solve ends as soon as
    # it is settled or, once the hand is oriented, the grasp point is already on the target (then
    # a polishing step would move it by less than a nanometre: the Jacobian and the step need not
    # be built for that).
    for iteration in range(max_iter + 1):
        pos, cols, axes, origins = chain_floats(chain, q)
        e_p = np.array([t - p for t, p in zip(target_floats, pos, strict=True)])
        if settled or iteration == max_iter or (not orienting and float(e_p @ e_p) < SETTLED_POSITION_M**2):
            break
        jacobian = chain_jacobian(pos, cols, axes, origins)
        jac_p = jacobian[0]  # (3,5)
        jjt = jac_p @ jac_p.T
        dq = _position_step(jac_p, jjt, e_p, damp_p)
        # A joint at a limit that the step would push past is held there: solved again without it,
        # the other joints do its share now instead of creeping over many steps.
        limits = zip(q.tolist(), lower_floats, upper_floats, strict=True)
        at_limit = any(v <= low or v >= high for v, low, high in limits)
        pinned = (q <= lower) & (dq < 0) | (q >= upper) & (dq > 0) if at_limit else None
        if pinned is not None and pinned.any():
            jacobian = jacobian * ~pinned
            jac_p = jacobian[0]
            jjt = jac_p @ jac_p.T
            dq = _position_step(jac_p, jjt, e_p, damp_p)
        # The last iterations polish the position alone, so the answer reaches the point exactly.
        orienting = orienting and iteration < max_iter - POLISH_ITERATIONS
        if orienting:
            # The hand's x axis is the approach; its z axis pinned near roll_ref fixes the wrist
            # roll, so one grasp style holds everywhere. Roll is weighted lower: the approach matters more.
            jac_o = np.concatenate((jacobian[1], ROLL_WEIGHT * jacobian[2]))  # (6,5); np.vstack: 1.7× as long
            e_o = np.array(
                [a - x for a, x in zip(approach_floats, cols[0], strict=True)]
                + [ROLL_WEIGHT * (r - z) for r, z in zip(roll_floats, cols[2], strict=True)]
            )
            # An exact projector: a damped one lets the orientation task drag the position off.
            null = _EYE5 - _pseudo_inverse(jac_p, jjt) @ jac_p
            jo_null = jac_o @ null
            dq = dq + null @ np.linalg.solve(jo_null.T @ jo_null + damp_o, jo_null.T @ (e_o - jac_o @ dq))
        step = math.sqrt(float(dq @ dq))
        if step > 0.2:  # keep steps inside the linear regime
            dq *= 0.2 / step
        q = np.minimum(np.maximum(q + dq, lower), upper)  # np.clip's wrapper costs twice as much
        if step < (ORIENTED_STEP_RAD if orienting else SETTLED_STEP_RAD):
            # Settled: the orientation phase hands over to the polish, the polish is done. Every
            # further iteration would turn the hand by thousandths of a degree, or move it by well
            # under a micrometre.
            settled = not orienting
            orienting = False
    position_error = math.sqrt(float(e_p @ e_p))
    facing = sum(a * x for a, x in zip(approach_floats, cols[0], strict=True))
    approach_error = math.acos(min(max(facing, -1.0), 1.0))
    if position_error > position_tol:
        reason = f"out of reach: the grasp point stays {position_error * 1000:.1f} mm from the target"
    elif approach_error > approach_tol:
        reason = f"reachable, but only {np.degrees(approach_error):.0f}° off the wanted approach"
    else:
        reason = "ok"
    return IKResult(q, reason == "ok", position_error, approach_error, reason)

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
from typing import Literal, NamedTuple

import numpy as np
from numba import njit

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


@dataclass(frozen=True)
class Chain:
    """A serial chain from ``torso`` to one frame; ``joints`` include fixed ones."""

    tip: str
    joints: tuple[ChainJoint, ...]
    offsets: tuple[float, ...] = ()  # per revolute joint: true angle = reported + offset (none: zero)

    @cached_property
    def revolute(self) -> tuple[ChainJoint, ...]:
        return tuple(j for j in self.joints if j.axis is not None)

    # Built once per chain, read-only: predict asks for an arm's limits a few times per call.
    @cached_property
    def lower(self) -> np.ndarray:
        return _read_only(np.array([j.lower for j in self.revolute]))

    @cached_property
    def upper(self) -> np.ndarray:
        return _read_only(np.array([j.upper for j in self.revolute]))

    @cached_property
    def arrays(self) -> ChainArrays:
        return ChainArrays(
            _read_only(np.array([j.origin_xyz for j in self.joints], float)),
            _read_only(np.array([j.origin_rot for j in self.joints], float)),
            _read_only(np.array([not np.array_equal(j.origin_rot, np.eye(3)) for j in self.joints])),
            _read_only(np.array([-1 if j.axis is None else j.axis for j in self.joints], np.int64)),
            _read_only(np.array(self.offsets or [0.0] * len(self.revolute), float)),
        )


class ChainArrays(NamedTuple):
    """A chain as the compiled FK and IK read it: per joint (fixed ones included) its origin's shift
    ``(J,3)``, rotation ``(J,3,3)``, whether that turns the frame ``(J,)``, and its axis ``(J,)``
    (0/1/2, −1 for a fixed joint); per revolute joint its encoder offset ``(n,)``."""

    shifts: np.ndarray
    turns: np.ndarray
    rotates: np.ndarray
    axis: np.ndarray
    offsets: np.ndarray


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


# The FK and the grasp IK are compiled (numba; cached on disk after the first run): a predict's IK
# takes a few Jacobians of one configuration, on which numpy's cost per call was most of the
# work, and numpy's batch FK made a temporary array for every product.


@njit(cache=True, nogil=True)
def _fk_into(
    arrays: ChainArrays,
    q: np.ndarray,
    pos: np.ndarray,
    rot: np.ndarray,
    axes: np.ndarray,
    origins: np.ndarray,
) -> None:
    """One configuration ``q`` ``(n,)``: writes the tip's position ``pos`` ``(3,)`` and rotation
    ``rot`` ``(3,3)`` (its columns are the tip's axes), and each revolute joint's world axis and
    origin, ``axes`` and ``origins`` ``(n,3)``."""
    shifts, turns, rotates, axis_of, offsets = arrays
    pos[:] = 0.0
    rot[:] = 0.0
    for i in range(3):
        rot[i, i] = 1.0
    k = 0
    for joint in range(len(axis_of)):
        for r in range(3):
            x, y, z = rot[r, 0], rot[r, 1], rot[r, 2]
            pos[r] += x * shifts[joint, 0] + y * shifts[joint, 1] + z * shifts[joint, 2]
            if rotates[joint]:
                for c in range(3):
                    rot[r, c] = x * turns[joint, 0, c] + y * turns[joint, 1, c] + z * turns[joint, 2, c]
        axis = axis_of[joint]
        if axis >= 0:  # a turn about one of the frame's axes mixes the other two
            cos, sin = math.cos(q[k] + offsets[k]), math.sin(q[k] + offsets[k])
            a, b = (axis + 1) % 3, (axis + 2) % 3
            for r in range(3):
                rot[r, a], rot[r, b] = cos * rot[r, a] + sin * rot[r, b], cos * rot[r, b] - sin * rot[r, a]
                axes[k, r] = rot[r, axis]
                origins[k, r] = pos[r]
            k += 1


@njit(cache=True, nogil=True)
def _fk_batch(arrays: ChainArrays, q: np.ndarray, pos: np.ndarray, rot: np.ndarray) -> None:
    axes, origins = np.empty((q.shape[1], 3)), np.empty((q.shape[1], 3))
    for row in range(q.shape[0]):
        _fk_into(arrays, q[row], pos[row], rot[row], axes, origins)


def chain_fk(chain: Chain, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward kinematics of a chain for a batch of configurations.

    q: ``(N, n_revolute)`` joint angles in the chain's order.
    Returns positions ``(N,3)`` and rotations ``(N,3,3)`` of the tip in the torso frame.
    """
    q = np.array(q, dtype=np.float64, order="C")  # a copy: the compiled code takes one kind of array
    if q.ndim != 2 or q.shape[1] != len(chain.revolute):
        raise ValueError(f"joint angles of shape {q.shape} for a chain of {len(chain.revolute)} joints")
    pos, rot = np.empty((len(q), 3)), np.empty((len(q), 3, 3))
    _fk_batch(chain.arrays, q, pos, rot)
    return pos, rot


@njit(cache=True, nogil=True)
def _jacobian_into(pos: np.ndarray, rot: np.ndarray, axes: np.ndarray, origins: np.ndarray, jac: np.ndarray) -> None:
    """The analytic Jacobians ``jac`` ``(3,3,n)`` of the tip's position and of its x and z axes
    (``[0]``, ``[1]``, ``[2]``) at the configuration ``_fk_into`` gave the rest for."""
    for k in range(axes.shape[0]):
        w0, w1, w2 = axes[k, 0], axes[k, 1], axes[k, 2]
        # A turn about the world axis w through o moves a point p by w × (p − o), a direction v by w × v.
        for task in range(3):
            if task == 0:
                v0, v1, v2 = pos[0] - origins[k, 0], pos[1] - origins[k, 1], pos[2] - origins[k, 2]
            else:
                column = 0 if task == 1 else 2
                v0, v1, v2 = rot[0, column], rot[1, column], rot[2, column]
            jac[task, 0, k] = w1 * v2 - w2 * v1
            jac[task, 1, k] = w2 * v0 - w0 * v2
            jac[task, 2, k] = w0 * v1 - w1 * v0


def chain_jacobian(chain: Chain, q: np.ndarray) -> np.ndarray:
    """The Jacobians ``(3, 3, n_revolute)`` of the tip's position and of its x and z axes with
    respect to the joint angles ``q`` ``(n_revolute,)``: what the grasp IK asks every step."""
    n = len(chain.revolute)
    pos, rot, axes, origins = np.empty(3), np.empty((3, 3)), np.empty((n, 3)), np.empty((n, 3))
    _fk_into(chain.arrays, np.array(q, float), pos, rot, axes, origins)
    jac = np.empty((3, 3, n))
    _jacobian_into(pos, rot, axes, origins, jac)
    return jac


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


@njit(cache=True, nogil=True)
def _inverse3(m: np.ndarray) -> tuple[np.ndarray, float]:
    """The inverse ``(3,3)`` of a 3×3 matrix ``m`` (all nan when it is singular) and its
    determinant, by cofactors: the grasp IK needs two every step, and LAPACK's general machinery
    costs more than the arithmetic here."""
    a, b, c, d, e, f, g, h, i = m[0, 0], m[0, 1], m[0, 2], m[1, 0], m[1, 1], m[1, 2], m[2, 0], m[2, 1], m[2, 2]
    cofactors = (e * i - f * h, f * g - d * i, d * h - e * g)
    det = a * cofactors[0] + b * cofactors[1] + c * cofactors[2]
    adjugate = np.array(
        [
            [cofactors[0], c * h - b * i, b * f - c * e],
            [cofactors[1], a * i - c * g, c * d - a * f],
            [cofactors[2], b * g - a * h, a * e - b * d],
        ]
    )
    if det == 0.0:
        return np.full((3, 3), np.nan), det
    return adjugate / det, det


@njit(cache=True, nogil=True)
def _pseudo_inverse(jac: np.ndarray, jjt: np.ndarray) -> np.ndarray:
    """``(n,3)`` the pseudo-inverse of a position Jacobian ``jac`` ``(3,n)`` (``jjt`` = J Jᵀ), as
    ``np.linalg.pinv(jac, rcond=1e-6)`` gives it: Jᵀ (J Jᵀ)⁻¹ while J is well conditioned (det /
    trace³ bounds its smallest squared singular value over its largest from below), the SVD's
    answer near a singularity."""
    trace = jjt[0, 0] + jjt[1, 1] + jjt[2, 2]
    inverse, det = _inverse3(jjt)
    if trace > 0.0 and det >= 1e-12 * trace**3:
        return np.ascontiguousarray(jac.T) @ inverse
    return np.ascontiguousarray(np.linalg.pinv(jac, 1e-6))


@njit(cache=True, nogil=True)
def _position_step(jac: np.ndarray, jjt: np.ndarray, error: np.ndarray, damping: float) -> np.ndarray:
    """``(n,)`` the damped least-squares joint step toward a position ``error`` ``(3,)`` for the
    position Jacobian ``jac`` ``(3,n)`` (``jjt`` = J Jᵀ), damped by λ = ``damping``."""
    return np.ascontiguousarray(jac.T) @ (_inverse3(jjt + damping**2 * np.eye(3))[0] @ error)


ROLL_WEIGHT = 0.3  # the wrist roll's weight in the grasp IK's orientation task, against the approach's 1
POLISH_ITERATIONS = 30  # position-only steps at the end of a grasp IK solve
SETTLED_STEP_RAD = 1e-8  # a joint step this small moves the grasp point by nanometres
SETTLED_POSITION_M = 1e-9  # a grasp point this close to its target has nothing left to polish
ORIENTED_STEP_RAD = 1e-5  # the orientation task's steps this small turn the hand by a thousandth of a degree


@njit(cache=True, nogil=True)
def _grasp_ik(
    arrays: ChainArrays,
    lower: np.ndarray,
    upper: np.ndarray,
    target: np.ndarray,
    approach: np.ndarray,
    roll_ref: np.ndarray,
    seed: np.ndarray,
    damping: float,
    max_iter: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``solve_grasp_ik``'s iterations, for unit ``approach`` and ``roll_ref`` ``(3,)``: the answer's
    joint angles ``(n,)``, its grasp point ``(3,)`` and its x axis ``(3,)``."""
    n = len(lower)
    pos, rot, axes, origins = np.empty(3), np.empty((3, 3)), np.empty((n, 3)), np.empty((n, 3))
    jacobian = np.empty((3, 3, n))
    damp_o = damping**2 * np.eye(n)
    q = np.minimum(np.maximum(seed, lower), upper)
    orienting = True  # until the orientation task settles or only the polishing iterations are left
    settled = False
    # Each pass begins with the FK at q, so the last one's is the answer's: the solve ends as soon as
    # it is settled or, once the hand is oriented, the grasp point is already on the target (then
    # a polishing step would move it by less than a nanometre: the Jacobian and the step need not
    # be built for that).
    for iteration in range(max_iter + 1):
        _fk_into(arrays, q, pos, rot, axes, origins)
        e_p = target - pos
        if settled or iteration == max_iter or (not orienting and e_p @ e_p < SETTLED_POSITION_M**2):
            break
        _jacobian_into(pos, rot, axes, origins, jacobian)
        jac_p = jacobian[0]  # (3,n)
        jjt = jac_p @ jac_p.T
        dq = _position_step(jac_p, jjt, e_p, damping)
        # A joint at a limit that the step would push past is held there: solved again without it,
        # the other joints do its share now instead of creeping over many steps.
        pinned = (q <= lower) & (dq < 0) | (q >= upper) & (dq > 0)
        if pinned.any():
            for k in range(n):
                if pinned[k]:
                    jacobian[:, :, k] = 0.0
            jjt = jac_p @ jac_p.T
            dq = _position_step(jac_p, jjt, e_p, damping)
        # The last iterations polish the position alone, so the answer reaches the point exactly.
        orienting = orienting and iteration < max_iter - POLISH_ITERATIONS
        if orienting:
            # The hand's x axis is the approach; its z axis pinned near roll_ref fixes the wrist
            # roll, so one grasp style holds everywhere. Roll is weighted lower: the approach matters more.
            jac_o = np.concatenate((jacobian[1], ROLL_WEIGHT * jacobian[2]))  # (6,n)
            e_o = np.concatenate((approach - rot[:, 0], ROLL_WEIGHT * (roll_ref - rot[:, 2])))
            # An exact projector: a damped one lets the orientation task drag the position off.
            null = np.eye(n) - _pseudo_inverse(jac_p, jjt) @ jac_p
            jo_null = jac_o @ null
            jo_null_t = np.ascontiguousarray(jo_null.T)
            dq = dq + null @ np.linalg.solve(jo_null_t @ jo_null + damp_o, jo_null_t @ (e_o - jac_o @ dq))
        step = math.sqrt(dq @ dq)
        if step > 0.2:  # keep steps inside the linear regime
            dq *= 0.2 / step
        q = np.minimum(np.maximum(q + dq, lower), upper)
        if step < (ORIENTED_STEP_RAD if orienting else SETTLED_STEP_RAD):
            # Settled: the orientation phase hands over to the polish, the polish is done. Every
            # further iteration would turn the hand by thousandths of a degree, or move it by well
            # under a micrometre.
            settled = not orienting
            orienting = False
    return q, pos.copy(), rot[:, 0].copy()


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
    if max_iter < 0:
        raise ValueError(f"max_iter must be ≥ 0, got {max_iter}")
    chain = arm_chain(arm, robot)
    # New writable float arrays, so that every call takes the one compiled version.
    target, seed = np.array(target, float), np.array(seed, float)
    approach = np.array(approach, float) / np.linalg.norm(approach)
    roll_ref = np.array(roll_ref, float) / np.linalg.norm(roll_ref)
    q, reached, x_axis = _grasp_ik(
        chain.arrays, chain.lower, chain.upper, target, approach, roll_ref, seed, float(damping), int(max_iter)
    )
    position_error = float(np.linalg.norm(target - reached))
    approach_error = math.acos(min(max(float(approach @ x_axis), -1.0), 1.0))
    if position_error > position_tol:
        reason = f"out of reach: the grasp point stays {position_error * 1000:.1f} mm from the target"
    elif approach_error > approach_tol:
        reason = f"reachable, but only {np.degrees(approach_error):.0f}° off the wanted approach"
    else:
        reason = "ok"
    return IKResult(q, reason == "ok", position_error, approach_error, reason)


def load_compiled() -> None:
    """Compile the FK and the grasp IK, or load them from numba's cache on disk: some 15 s the
    first time on a machine, under a second after. A server does it before it answers, so that its
    first predict does not wait for it."""
    rest = rest_posture("left")
    pos, poses = arm_fk("left", rest[None])
    solve_grasp_ik("left", pos[0], poses[0, :3, 0], poses[0, :3, 2], rest)

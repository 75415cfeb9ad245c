"""The G1-class robot as the rest of the code sees it: joint names and order, default pose, gains, limits.

Everything here is read from the MJCF (assets/g1_23dof.xml), where physics and gains are stated once.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from twist_lmo.config import PROJECT_ROOT, ConfigError

LEG_JOINTS = tuple(
    f"{side}_{name}_joint"
    for side in ("left", "right")
    for name in ("hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_pitch", "ankle_roll")
)
WAIST_JOINTS = ("waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint")
ARM_JOINTS = tuple(
    f"{side}_{name}_joint" for side in ("left", "right") for name in ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow")
)
UPPER_JOINTS = WAIST_JOINTS + ARM_JOINTS
JOINTS = LEG_JOINTS + UPPER_JOINTS  # observation order = actuator order = qpos order
FEET = ("left_foot", "right_foot")
HANDS = ("left_hand", "right_hand")
CONTACT_FORCE_N = 5.0  # a foot touches the ground above this normal force (the training env and the sim2sim world)


def resolve_path(path: str | Path) -> Path:
    p = Path(path)
    return p if p.is_absolute() else PROJECT_ROOT / p


def mjcf_sha256(path: str | Path) -> str:
    """SHA-256 over an MJCF file and, recursively, the files it includes (the model as authored)."""
    digest = hashlib.sha256()

    def feed(p: Path) -> None:
        text = p.read_bytes()
        digest.update(text)
        for inc in re.findall(rb'<include\s+file="([^"]+)"', text):
            feed(p.parent / inc.decode())

    feed(Path(path))
    return digest.hexdigest()


def quat_to_rot(q: np.ndarray) -> np.ndarray:
    """(N,4) w x y z → (N,3,3) rotation matrices (body → world)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    r = np.empty((len(q), 3, 3))
    r[:, 0, 0] = 1 - 2 * (y * y + z * z)
    r[:, 0, 1] = 2 * (x * y - w * z)
    r[:, 0, 2] = 2 * (x * z + w * y)
    r[:, 1, 0] = 2 * (x * y + w * z)
    r[:, 1, 1] = 1 - 2 * (x * x + z * z)
    r[:, 1, 2] = 2 * (y * z - w * x)
    r[:, 2, 0] = 2 * (x * z - w * y)
    r[:, 2, 1] = 2 * (y * z + w * x)
    r[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return r


@dataclass(frozen=True)
class Robot:
    """Indices and constants of one compiled model; cheap to pass around, no simulation state."""

    model: mujoco.MjModel
    mjcf_path: Path
    joint_names: tuple[str, ...]
    qpos_adr: np.ndarray  # (23,) qpos address per joint, in JOINTS order
    dof_adr: np.ndarray  # (23,) qvel address per joint
    actuator_ids: np.ndarray  # (23,) actuator per joint
    leg_idx: np.ndarray  # positions of leg joints within JOINTS
    upper_idx: np.ndarray
    default_qpos: np.ndarray  # (nq,) the "stand" keyframe
    default_joint_pos: np.ndarray  # (23,)
    kp: np.ndarray  # (23,)
    kd: np.ndarray  # (23,)
    effort_limit: np.ndarray  # (23,)
    joint_range: np.ndarray  # (23, 2)
    foot_site_ids: np.ndarray
    foot_touch_sensor_adr: np.ndarray
    hand_body_ids: np.ndarray
    torso_body_id: int
    pelvis_body_id: int
    foot_geom_ids: np.ndarray

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    @property
    def num_legs(self) -> int:
        return len(self.leg_idx)

    @property
    def model_name(self) -> str:
        return self.mjcf_path.stem

    @property
    def stand_height(self) -> float:
        return float(self.default_qpos[2])

    @property
    def mjcf_sha256(self) -> str:
        return mjcf_sha256(self.mjcf_path)

    @classmethod
    def load(cls, mjcf: str | Path, joint_names: tuple[str, ...] = JOINTS) -> "Robot":
        path = resolve_path(mjcf)
        if not path.is_file():
            raise ConfigError(f"robot model not found: {path}")
        model = mujoco.MjModel.from_xml_path(str(path))
        return cls.from_model(model, path, joint_names)

    @classmethod
    def from_model(cls, model: mujoco.MjModel, path: Path, joint_names: tuple[str, ...] = JOINTS) -> "Robot":
        def jid(name: str) -> int:
            i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if i < 0:
                raise ConfigError(f"{path.name}: the model has no joint '{name}' (needed by the controller)")
            return i

        def named(kind: mujoco.mjtObj, name: str) -> int:
            i = mujoco.mj_name2id(model, kind, name)
            if i < 0:
                raise ConfigError(f"{path.name}: the model has no {kind.name[6:].lower()} '{name}'")
            return i

        joint_ids = np.array([jid(n) for n in joint_names])
        actuator_by_joint = {int(model.actuator_trnid[a, 0]): a for a in range(model.nu)}
        missing = [n for n, j in zip(joint_names, joint_ids) if int(j) not in actuator_by_joint]
        if missing:
            raise ConfigError(f"{path.name}: joints without an actuator: {missing}")
        act = np.array([actuator_by_joint[int(j)] for j in joint_ids])
        key = named(mujoco.mjtObj.mjOBJ_KEY, "stand")
        qpos0 = model.key_qpos[key].copy()
        qadr = model.jnt_qposadr[joint_ids].copy()
        gain = model.actuator_gainprm[act, 0].copy()
        kd = -model.actuator_biasprm[act, 2].copy()
        touch_adr = np.array(
            [model.sensor_adr[named(mujoco.mjtObj.mjOBJ_SENSOR, f"{f}_force")] for f in FEET], dtype=np.int64
        )
        leg = np.array([joint_names.index(n) for n in LEG_JOINTS if n in joint_names])
        upper = np.array([i for i in range(len(joint_names)) if i not in set(leg.tolist())], dtype=np.int64)
        return cls(
            model=model,
            mjcf_path=path,
            joint_names=tuple(joint_names),
            qpos_adr=qadr,
            dof_adr=model.jnt_dofadr[joint_ids].copy(),
            actuator_ids=act,
            leg_idx=leg,
            upper_idx=upper,
            default_qpos=qpos0,
            default_joint_pos=qpos0[qadr].copy(),
            kp=gain,
            kd=kd,
            effort_limit=model.actuator_forcerange[act, 1].copy(),
            joint_range=model.jnt_range[joint_ids].copy(),
            foot_site_ids=np.array([named(mujoco.mjtObj.mjOBJ_SITE, f) for f in FEET]),
            foot_touch_sensor_adr=touch_adr,
            hand_body_ids=np.array([named(mujoco.mjtObj.mjOBJ_BODY, h) for h in HANDS]),
            torso_body_id=named(mujoco.mjtObj.mjOBJ_BODY, "torso_link"),
            pelvis_body_id=named(mujoco.mjtObj.mjOBJ_BODY, "pelvis"),
            foot_geom_ids=np.array([named(mujoco.mjtObj.mjOBJ_GEOM, f) for f in FEET]),
        )

    def describe(self) -> dict:
        """The robot facts that deployment metadata carries."""
        return {
            "mjcf": str(self.mjcf_path.relative_to(PROJECT_ROOT)) if self.mjcf_path.is_relative_to(PROJECT_ROOT) else str(self.mjcf_path),
            "mjcf_sha256": self.mjcf_sha256,
            "joint_names": list(self.joint_names),
            "action_joint_names": [self.joint_names[i] for i in self.leg_idx],
            "default_joint_pos": self.default_joint_pos.tolist(),
            "kp": self.kp.tolist(),
            "kd": self.kd.tolist(),
            "effort_limit": self.effort_limit.tolist(),
            "joint_range": self.joint_range.tolist(),
            "physics_dt": float(self.model.opt.timestep),
            "stand_height": self.stand_height,
        }

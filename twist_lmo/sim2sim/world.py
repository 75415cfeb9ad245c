"""The sim server's own MuJoCo: any model of the robot, joints mapped by name, driven by our PD.

The model's own actuators are replaced: every joint gets a PD actuator built from the export's Kp, Kd and effort
limits, ``tau = clip(kp (q* - q) - kd dq, -limit, limit)`` at every physics step, the same for any MJCF. It is a
MuJoCo actuator (fixed gain, affine bias, force range) so the substeps run in MuJoCo's C loop
(``mj_step(..., nstep)``); the default integrator is Euler, which keeps that PD explicit, the way a robot's joint
controller runs (implicit only in the joints' own damping). Joints of the model that the export does not name
(e.g. wrists) are held at their default angle by the model's own position gains when it has them, else by
HOLD_GAINS. A joint the export names and the model lacks is an error naming it.
By default the physics is harder than training: dt 0.001 s, 20 substeps per 50 Hz step, Newton with an elliptic
friction cone and far more solver iterations, explicit PD (training: dt 0.005 x 4, elliptic, 10 iterations,
implicitfast with the model's position actuators).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from twist_lmo.commands import yaw_of
from twist_lmo.footsteps import count_steps
from twist_lmo.robot import CONTACT_FORCE_N, quat_to_rot
from twist_lmo.sim2sim.metadata import ExportFacts

HOLD_GAINS = (20.0, 1.0, 25.0)  # kp, kd, effort limit for extra joints without a position actuator


_HINGE, _SLIDE, _FREE = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE), int(mujoco.mjtJoint.mjJNT_FREE)


class WorldError(ValueError):
    """The model cannot run this controller (missing joint, no floating base); the message says which."""


@dataclass(frozen=True)
class Physics:
    dt: float = 0.001
    integrator: str = "Euler"
    solver: str = "Newton"
    cone: str = "elliptic"
    iterations: int = 100
    ls_iterations: int = 50
    tolerance: float = 1e-10
    impratio: float = 1.0

    def apply(self, m: mujoco.MjModel) -> None:
        m.opt.timestep = self.dt
        m.opt.integrator = _enum(mujoco.mjtIntegrator, "mjINT_", self.integrator)
        m.opt.solver = _enum(mujoco.mjtSolver, "mjSOL_", self.solver)
        m.opt.cone = _enum(mujoco.mjtCone, "mjCONE_", self.cone)
        m.opt.iterations = int(self.iterations)
        m.opt.ls_iterations = int(self.ls_iterations)
        m.opt.tolerance = float(self.tolerance)
        m.opt.impratio = float(self.impratio)

    def describe(self) -> dict:
        return {k: getattr(self, k) for k in ("dt", "integrator", "solver", "cone", "iterations", "ls_iterations", "tolerance", "impratio")}


def _enum(kind, prefix: str, name: str):
    try:
        return getattr(kind, prefix + name.upper())
    except AttributeError:
        known = [n[len(prefix):].lower() for n in dir(kind) if n.startswith(prefix)]
        raise WorldError(f"unknown {prefix.strip('_')} '{name}' (known: {', '.join(known)})") from None


def load_spec(path: Path) -> mujoco.MjSpec:
    """Parse the MJCF (checking that it compiles); a model without a ground plane gets one (a bare robot file is
    enough)."""
    if not path.is_file():
        raise WorldError(f"robot model not found: {path}")
    try:
        spec = mujoco.MjSpec.from_file(str(path))
        model = spec.compile()
    except ValueError as e:
        raise WorldError(f"{path}: MuJoCo cannot load it: {e}") from None
    if not np.any(model.geom_type == int(mujoco.mjtGeom.mjGEOM_PLANE)):
        spec.worldbody.add_geom(name="sim2sim_floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05],
                                contype=1, conaffinity=1)
    return spec


def pd_actuators(spec: mujoco.MjSpec, joints: list[str], kp: np.ndarray, kd: np.ndarray, limit: np.ndarray) -> mujoco.MjModel:
    """The model with its actuators replaced by one PD actuator per joint, in ``joints`` order (ctrl = q*)."""
    for a in list(spec.actuators):
        spec.delete(a)
    for name, p, d, lim in zip(joints, kp, kd, limit):
        a = spec.add_actuator(name=f"sim2sim_pd_{name}", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        a.gaintype, a.biastype = mujoco.mjtGain.mjGAIN_FIXED, mujoco.mjtBias.mjBIAS_AFFINE
        a.gainprm[0], a.biasprm[1], a.biasprm[2] = p, -p, -d
        a.forcelimited, a.forcerange = True, [-lim, lim]
    return spec.compile()


def where_sorted(order: np.ndarray) -> np.ndarray:
    """Inverse of a permutation: where each original item went."""
    where = np.empty(len(order), np.int64)
    where[order] = np.arange(len(order))
    return where


class World:
    def __init__(self, facts: ExportFacts, mjcf: Path, physics: Physics, terminations: dict | None = None):
        self.facts = facts
        self.path = Path(mjcf)
        self.physics = physics
        spec = load_spec(self.path)
        for k, j in enumerate(spec.joints):  # the PD actuators name their joints
            if not j.name:
                j.name = f"sim2sim_joint_{k}"
        m = spec.compile()
        self.substeps = int(round(facts.control_dt / physics.dt))
        if self.substeps < 1 or abs(self.substeps * physics.dt - facts.control_dt) > 1e-9:
            raise WorldError(f"physics dt {physics.dt} does not divide the control period {facts.control_dt}")
        term = terminations or facts.terminations()
        self.min_height, self.max_tilt = float(term["min_height"]), float(term["max_tilt"])

        def jid(name: str) -> int:
            return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)

        missing = [n for n in facts.joint_names if jid(n) < 0]
        if missing:
            have = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt)]
            raise WorldError(f"{self.path.name}: the model lacks joints the controller drives: {missing} (its joints: {have})")
        ids = np.array([jid(n) for n in facts.joint_names])
        wrong = [n for n, j in zip(facts.joint_names, ids) if int(m.jnt_type[j]) not in (_HINGE, _SLIDE)]
        if wrong:
            raise WorldError(f"{self.path.name}: joints {wrong} are not hinge or slide joints")
        free = np.flatnonzero(m.jnt_type == _FREE)
        if len(free) == 0:
            raise WorldError(f"{self.path.name}: no free joint (the robot needs a floating base)")
        self.root_body = int(m.jnt_bodyid[free[0]])
        self.root_q = int(m.jnt_qposadr[free[0]])
        self.root_v = int(m.jnt_dofadr[free[0]])
        self.qadr = m.jnt_qposadr[ids].copy()
        self.dadr = m.jnt_dofadr[ids].copy()
        self.num_joints = len(ids)
        self.action_idx = facts.action_idx
        self.upper_idx = facts.upper_idx

        # extra 1-dof joints: held at their default by the model's position gains (or HOLD_GAINS)
        mapped = set(ids.tolist())
        extra = [j for j in range(m.njnt) if j not in mapped and int(m.jnt_type[j]) in (_HINGE, _SLIDE)]
        self.extra_names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in extra]
        ekp, ekd, elim = [], [], []
        for j in extra:
            acts = [a for a in range(m.nu) if int(m.actuator_trntype[a]) == int(mujoco.mjtTrn.mjTRN_JOINT) and m.actuator_trnid[a, 0] == j]
            a = acts[0] if acts else None
            if a is not None and m.actuator_gainprm[a, 0] > 0 and m.actuator_biasprm[a, 1] < 0:
                ekp.append(float(m.actuator_gainprm[a, 0]))
                ekd.append(float(max(-m.actuator_biasprm[a, 2], 0.0)))
                elim.append(float(m.actuator_forcerange[a, 1]) if m.actuator_forcelimited[a] else 1e3)
            else:
                ekp.append(HOLD_GAINS[0])
                ekd.append(HOLD_GAINS[1])
                elim.append(HOLD_GAINS[2])
        # every PD-driven joint, in qpos order: the PD actuators replace the model's own
        e = np.array(extra, np.int64)
        jids = np.concatenate([ids, e]).astype(np.int64)
        order = np.argsort(m.jnt_qposadr[jids], kind="stable")
        self.pd_qadr = m.jnt_qposadr[jids][order]
        self.pd_kp = np.concatenate([facts.kp, ekp])[order]
        self.pd_kd = np.concatenate([facts.kd, ekd])[order]
        self.pd_lim = np.concatenate([facts.effort_limit, elim])[order]
        names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, int(j)) for j in jids[order]]
        pd_of = where_sorted(order)  # PD actuator of each joint in jids
        held = np.zeros(len(order), bool)
        held[pd_of[self.num_joints:]] = True
        m = self.model = pd_actuators(spec, names, self.pd_kp, np.where(held, 0.0, self.pd_kd), self.pd_lim)
        physics.apply(m)
        # Held extra joints (often light, e.g. a wrist): their damping is the joint's own (implicit, stable for any
        # inertia) and their reflected inertia at least kp dt^2, so the explicit hold spring is stable at this dt.
        dofs = m.jnt_dofadr[jids[order][held]]
        m.dof_damping[dofs] += self.pd_kd[held]
        m.dof_armature[dofs] = np.maximum(m.dof_armature[dofs], self.pd_kp[held] * physics.dt**2)
        self.data = mujoco.MjData(m)
        self.pd_of_joint = pd_of[: self.num_joints]  # PD actuator of each export joint
        self.pd_of_action = self.pd_of_joint[self.action_idx]
        self.pd_of_upper = self.pd_of_joint[self.upper_idx]

        # start pose: the model's "stand" keyframe (else its qpos0); the export's default angles on its joints
        key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "stand")
        self.qpos0 = (m.key_qpos[key] if key >= 0 else m.qpos0).copy()
        self.qpos0[self.qadr] = facts.default_joint_pos
        self.targets = self.qpos0[self.pd_qadr].copy()

        def body(name: str, fallback: int) -> int:
            i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
            return i if i >= 0 else fallback

        self.torso_body = body("torso_link", self.root_body)
        names = facts.joint_names
        elbow = {}
        for s in ("left", "right"):
            j = f"{s}_elbow_joint"
            elbow[s] = int(m.jnt_bodyid[ids[names.index(j)]]) if j in names else self.torso_body
        self.payload_bodies = np.array([body("left_hand", elbow["left"]), body("right_hand", elbow["right"]), self.torso_body])
        self.nominal_mass = m.body_mass.copy()
        self.foot_bodies = []
        for s in ("left", "right"):
            jn = f"{s}_ankle_roll_joint"
            b = int(m.jnt_bodyid[ids[names.index(jn)]]) if jn in names else body(f"{s}_ankle_roll_link", -1)
            if b < 0:
                raise WorldError(f"{self.path.name}: cannot find the {s} foot (no {jn})")
            self.foot_bodies.append(b)
        sites = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{s}_foot") for s in ("left", "right")]
        self._foot_sites = sites if min(sites) >= 0 else None  # the training model's sole sites, else the ankle bodies
        # body -> foot index (0, 1) for the subtree below each ankle, -1 elsewhere; robot bodies vs the world
        self.body_foot = np.full(m.nbody, -1, np.int64)
        for k, fb in enumerate(self.foot_bodies):
            for b in range(m.nbody):
                p = b
                while p > 0 and p != fb:
                    p = int(m.body_parentid[p])
                if p == fb:
                    self.body_foot[b] = k
        self.robot_body = np.zeros(m.nbody, bool)
        for b in range(1, m.nbody):
            p = b
            while int(m.body_parentid[p]) != 0:
                p = int(m.body_parentid[p])
            self.robot_body[b] = p == self.root_body
        self.payload = np.zeros(3)
        self.tau = np.zeros(self.num_joints)
        self._contact_cache = None
        self._f6 = np.zeros(6)
        self.prev_contact = np.array([True, True])
        self.swing_peak = np.zeros(2)
        self.reset()

    # ------------------------------------------------------------------------------------------------------
    def reset(self) -> None:
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[:] = self.qpos0
        d.qvel[:] = 0.0
        self.targets = self.qpos0[self.pd_qadr].copy()
        d.ctrl[:] = self.targets
        self.set_payload(np.zeros(3))
        d.xfrc_applied[:] = 0.0
        mujoco.mj_forward(m, d)
        self._contact_cache = None
        self.prev_contact = self.foot_contact()[1]
        self.swing_peak = np.zeros(2)
        self.sim_t = 0.0

    def set_payload(self, kg: np.ndarray) -> None:
        kg = np.asarray(kg, float)
        if np.array_equal(kg, self.payload):
            return
        mass = self.nominal_mass.copy()
        np.add.at(mass, self.payload_bodies, kg)
        self.model.body_mass[:] = np.maximum(mass, 1e-6 * (self.nominal_mass > 0))
        # re-derive the mass constants (subtree masses, which subtree_com divides by) on a scratch data: mj_setConst
        # moves the data it is given to qpos0
        mujoco.mj_setConst(self.model, mujoco.MjData(self.model))
        self.payload = kg.copy()

    def step(self, leg_targets: np.ndarray, upper_targets: np.ndarray, wrench: np.ndarray, sample_every: int = 0) -> list:
        """One control period: PD at every physics step towards the targets, under a torso wrench (world frame).

        With ``sample_every`` > 0, returns controller sensor samples taken after each physics step (for delays).
        """
        m, d = self.model, self.data
        t = self.targets
        t[self.pd_of_action] = leg_targets
        t[self.pd_of_upper] = upper_targets
        d.ctrl[:] = t
        d.xfrc_applied[self.torso_body] = wrench
        samples = []
        if sample_every:
            for _ in range(self.substeps):
                mujoco.mj_step(m, d)
                samples.append(self.sensors())
        else:
            mujoco.mj_step(m, d, nstep=self.substeps)
        self.tau = d.actuator_force[self.pd_of_joint].copy()
        self._contact_cache = None
        # derived positions and velocities (com, body velocities) of the new state, as the training env reads them
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        self.sim_t += self.substeps * self.physics.dt
        return samples

    # ------------------------------------------------------------------------------------------------------
    def base(self):
        d = self.data
        q = d.qpos[self.root_q + 3 : self.root_q + 7]
        return d.qpos[self.root_q : self.root_q + 3], q, quat_to_rot(q[None])[0]

    def sensors(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, np.ndarray]:
        """What the robot measures: gyro (body frame), projected gravity, joint positions and velocities, yaw (the
        IMU orientation's heading), and each sole minus the pelvis in world axes (what the legs' forward kinematics
        turned by the IMU orientation give; the leg odometry's input)."""
        d = self.data
        _, _, rot = self.base()
        return (d.qvel[self.root_v + 3 : self.root_v + 6].copy(), -rot[2, :].copy(), d.qpos[self.qadr].copy(), d.qvel[self.dadr].copy(),
                float(yaw_of(rot)), self._soles() - d.xpos[self.root_body])

    def _soles(self) -> np.ndarray:
        """(2, 3) world position of each sole: the model's foot sites, ankle bodies for a model without them (a copy)."""
        d = self.data
        return d.site_xpos[self._foot_sites].copy() if self._foot_sites is not None else d.xpos[self.foot_bodies].copy()

    def foot_heights(self) -> np.ndarray:
        """Height of each sole, m."""
        return self._soles()[:, 2]

    def foot_contact(self) -> tuple[np.ndarray, np.ndarray]:
        """Normal contact force (N) on each foot from the ground, and whether it exceeds CONTACT_FORCE_N."""
        if self._contact_cache is None:
            self._contact_cache = self._foot_contact()
        return self._contact_cache

    def _foot_contact(self) -> tuple[np.ndarray, np.ndarray]:
        m, d = self.model, self.data
        force = np.zeros(2)
        for i in range(d.ncon):
            c = d.contact[i]
            b1, b2 = int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])
            f1, f2 = self.body_foot[b1], self.body_foot[b2]
            foot = f1 if f1 >= 0 and not self.robot_body[b2] else (f2 if f2 >= 0 and not self.robot_body[b1] else -1)
            if foot >= 0:
                mujoco.mj_contactForce(m, d, i, self._f6)
                force[foot] += abs(self._f6[0])
        return force, force > CONTACT_FORCE_N

    def robot_state(self) -> dict:
        d = self.data
        pos, quat, rot = self.base()
        v_world = d.qvel[self.root_v : self.root_v + 3]
        w_body = d.qvel[self.root_v + 3 : self.root_v + 6]
        lin_body = rot.T @ v_world
        grav = -rot[2, :]
        _, contact = self.foot_contact()
        touchdown, self.swing_peak = count_steps(contact, self.prev_contact, self.foot_heights(), self.swing_peak)
        touchdowns = int(np.sum(touchdown))
        self.prev_contact = contact
        fell = bool(pos[2] < self.min_height or grav[2] > -np.cos(self.max_tilt))
        return {
            "xy": pos[:2].tolist(),
            "yaw": float(yaw_of(rot)),
            "planar_speed": float(np.hypot(lin_body[0], lin_body[1])),
            "yaw_rate": float(w_body[2]),
            "height": float(pos[2]),
            "com_xy": d.subtree_com[self.root_body, :2].tolist(),
            "torso_ang_vel": d.cvel[self.torso_body, :3].tolist(),
            "touchdowns": touchdowns,
            "contact": contact.tolist(),
            "fell": fell,
            "quat": quat.tolist(),
        }

    def describe(self) -> dict:
        return {
            "mjcf": str(self.path),
            "physics": self.physics.describe(),
            "substeps": self.substeps,
            "extra_joints_held": self.extra_names,
            "pd": "tau = clip(kp (q* - q) - kd dq, +-effort_limit) at every physics step (PD actuators replace the model's)",
        }

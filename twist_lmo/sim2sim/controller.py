"""The exported controller as the sim server runs it: twist_lmo.deploy's loader plus privileged terms from the sim.

A deployable (student) export needs only the measurements; a teacher export also observes privileged terms, which
the sim server can provide from its ground truth (``privileged``), so a teacher can be validated here too.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

BACKEND_ALIASES = {"jit": "torchscript", "torchscript": "torchscript", "onnx": "onnx"}


class ControllerError(ValueError):
    pass


def load_controller(exported: str | Path, backend: str, robot_joint_names, threads: int = 1):
    """twist_lmo.deploy's controller for this export, its backend running on ``threads`` threads."""
    if backend not in BACKEND_ALIASES:
        raise ControllerError(f"unknown backend '{backend}' (choose onnx or jit)")
    from twist_lmo import deploy  # noqa: PLC0415

    return deploy.load_controller(exported, backend=BACKEND_ALIASES[backend], robot_joint_names=list(robot_joint_names), threads=threads)


def controller_metadata(ctrl) -> dict:
    meta = getattr(ctrl, "metadata", None)
    if meta is None:
        meta = ctrl.policy.meta
    return meta


def privileged_terms(meta: dict) -> list[tuple[str, int]]:
    obs = meta.get("observation") or {}
    if "privileged" not in (obs.get("groups") or []):
        return []
    return [(t["name"], int(t["size"])) for t in obs.get("privileged_terms") or []]


class Privileged:
    """The privileged observation (raw units) from the sim's ground truth, term by term as the training env."""

    SUPPORTED = ("base_lin_vel", "position_error", "base_height", "foot_contact_forces", "foot_heights", "friction",
                 "mass_and_com", "gain_scales", "payloads", "action_delay")

    def __init__(self, terms: list[tuple[str, int]], world, ctrl):
        unknown = [n for n, _ in terms if n not in self.SUPPORTED]
        if unknown:
            raise ControllerError(f"the policy observes privileged terms the sim server cannot provide: {unknown} "
                                  f"(it provides {list(self.SUPPORTED)})")
        self.terms = terms
        self.world = world
        self.ctrl = ctrl  # its reference drives the heading and position goals, as in training
        self.heading_goal = np.zeros(1)
        self.position_goal = np.zeros((1, 2))
        import mujoco  # noqa: PLC0415

        m = world.model
        geoms = [g for g in range(m.ngeom) if world.body_foot[m.geom_bodyid[g]] >= 0 and m.geom_contype[g]]
        self.friction = float(m.geom_friction[geoms[0], 0]) if geoms else 1.0

    def __call__(self) -> np.ndarray:
        """The privileged frame for the coming tick."""
        w = self.world
        d = w.data
        pos, _, rot = w.base()
        parts = []
        for name, size in self.terms:
            if name == "base_lin_vel":
                v = rot.T @ d.qvel[w.root_v : w.root_v + 3]
            elif name == "position_error":
                v = self._position_error(pos, rot)
            elif name == "base_height":
                v = pos[2:3]
            elif name == "foot_contact_forces":
                v = w.foot_contact()[0]
            elif name == "foot_heights":
                v = w.foot_heights()
            elif name == "friction":
                v = np.array([self.friction])
            elif name == "mass_and_com":
                v = np.array([1.0, 0.0, 0.0, 0.0])
            elif name == "gain_scales":
                v = np.array([1.0, 1.0])
            elif name == "payloads":
                v = w.payload
            else:  # action_delay
                v = np.zeros(1)
            v = np.asarray(v, float).reshape(-1)
            if v.size != size:
                raise ControllerError(f"privileged term '{name}' has size {size} in the export, the sim provides {v.size}")
            parts.append(v)
        return np.concatenate(parts) if parts else np.zeros(0)

    def _position_error(self, pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
        """The position goal (commands.advance_position_goal) minus the base, heading frame, turned by a heading goal
        of its own: the training env's, from the true yaw and integrated through this tick (the controller's own
        goal is built from the measured yaw, and only in its coming step). Both restart at the base on the
        controller's first tick after a reset."""
        from twist_lmo.commands import advance_heading_goal, advance_position_goal, rotate_planar, yaw_of  # noqa: PLC0415

        c = self.ctrl
        xy, yaw = pos[None, :2], yaw_of(rot)[None]
        if c.first[0]:
            self.heading_goal, self.position_goal = yaw.copy(), xy.copy()
            error = np.zeros((1, 2))
        else:
            self.heading_goal, _ = advance_heading_goal(self.heading_goal, yaw, c.reference[:, 2], c.spec)
            self.position_goal, error = advance_position_goal(self.position_goal, xy, self.heading_goal, c.reference[:, :2], c.reference_command, c.spec)
        return rotate_planar(error, -yaw)[0]

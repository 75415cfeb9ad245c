"""Left-right mirroring of observations and actions, for rsl-rl's symmetry extension (data augmentation).

Each observation term declares how it mirrors (a permutation within the term and a sign per element); the group
mirror is assembled from the schema, so it follows any term selection and history length.
Enable with ``train.runner.algorithm.symmetry_cfg`` (see cfg/teacher.yaml).
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict

from twist_lmo.robot import JOINTS, LEG_JOINTS
from twist_lmo.schema import ObsGroup


def _mirror_name(name: str) -> str:
    if name.startswith("left_"):
        return "right_" + name[5:]
    if name.startswith("right_"):
        return "left_" + name[6:]
    return name


def joint_mirror(names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Permutation and signs mirroring joint vectors: left ↔ right, roll and yaw joints change sign."""
    perm = np.array([names.index(_mirror_name(n)) for n in names])
    sign = np.array([-1.0 if ("roll" in n or "yaw" in n) else 1.0 for n in names])
    return perm, sign


_J_PERM, _J_SIGN = joint_mirror(JOINTS)
_A_PERM, _A_SIGN = joint_mirror(LEG_JOINTS)


def action_mirror(num_actions: int) -> tuple[np.ndarray, np.ndarray]:
    """Permutation and signs mirroring actions: the legs' as their joints; a step request (the action after them,
    gait.py ``step_request``) changes sign, since the mirrored robot starts its swing with the other leg."""
    if num_actions == len(LEG_JOINTS):
        return _A_PERM, _A_SIGN
    if num_actions == len(LEG_JOINTS) + 1:
        return np.append(_A_PERM, len(LEG_JOINTS)), np.append(_A_SIGN, -1.0)
    raise ValueError(f"{num_actions} actions: the mirror knows the {len(LEG_JOINTS)} leg joints and an optional step request")


# term → (permutation within the term or None, signs)
TERM_MIRRORS = {
    "command": (None, [1, -1, -1, 1]),
    "reference": (None, [1, -1, -1, 1]),
    "heading_error": (None, [-1]),
    "gait_clock": (None, [-1, -1]),  # the mirrored gait is half a period away: sin, cos change sign
    "base_ang_vel": (None, [-1, 1, -1]),
    "projected_gravity": (None, [1, -1, 1]),
    "joint_pos_rel": (_J_PERM, _J_SIGN),
    "joint_vel": (_J_PERM, _J_SIGN),
    "odometry_position_error": (None, [1, -1]),
    "odometry_lin_vel": (None, [1, -1]),
    "odometry_stance_vel": (None, [1, -1]),
    "base_lin_vel": (None, [1, -1, 1]),
    "position_error": (None, [1, -1]),
    "lin_vel_error_mean": (None, [1, -1]),
    "base_height": (None, [1]),
    "com_offset": (None, [1, -1]),
    "com_lin_vel": (None, [1, -1]),
    "foot_contact_forces": ([1, 0], [1, 1]),
    "foot_heights": ([1, 0], [1, 1]),
    "friction": (None, [1]),
    "mass_and_com": (None, [1, 1, -1, 1]),
    "gain_scales": (None, [1, 1]),
    "payloads": ([1, 0, 2], [1, 1, 1]),
    "action_delay": (None, [1]),
}


def group_mirror(group: ObsGroup) -> tuple[np.ndarray, np.ndarray]:
    """Index and sign vectors over a whole group (all history frames)."""
    perm, sign, offset = [], [], 0
    for t in group.terms:
        if t.name == "last_action":
            p, s = action_mirror(t.size)
        elif t.name in TERM_MIRRORS:
            p, s = TERM_MIRRORS[t.name]
        else:
            raise KeyError(f"observation term '{t.name}' has no mirror rule in twist_lmo/mdp/symmetry.py")
        p = np.arange(t.size) if p is None else np.asarray(p)
        perm.append(offset + p)
        sign.append(np.asarray(s, float))
        offset += t.size
    frame_perm, frame_sign = np.concatenate(perm), np.concatenate(sign)
    frames = group.history_length + 1
    full_perm = np.concatenate([frame_perm + k * group.frame_size for k in range(frames)])
    return full_perm, np.tile(frame_sign, frames)


class _Mirrors:
    def __init__(self, schema, device):
        self.groups = {}
        for g in schema.groups:
            p, s = group_mirror(g)
            self.groups[g.name] = (torch.as_tensor(p, device=device), torch.as_tensor(s, dtype=torch.float32, device=device))
        perm, sign = action_mirror(int(schema.meta["num_actions"]))
        self.action = (torch.as_tensor(perm, device=device), torch.as_tensor(sign, dtype=torch.float32, device=device))


def mirror_augment(env, obs: TensorDict | None = None, actions: torch.Tensor | None = None):
    """rsl-rl's data_augmentation_func: returns (obs with mirrored copies appended, actions likewise)."""
    device = obs.device if obs is not None else actions.device
    key = ("_twist_lmo_mirrors", str(device))
    mirrors = getattr(env, "_mirror_cache", {}).get(key)
    if mirrors is None:
        mirrors = _Mirrors(env.env.schema, device)
        env._mirror_cache = {**getattr(env, "_mirror_cache", {}), key: mirrors}
    out_obs = None
    if obs is not None:
        data = {}
        for name in obs.keys():
            x = obs[name]
            perm, sign = mirrors.groups[name]
            data[name] = torch.cat([x, x[:, perm] * sign], dim=0)
        out_obs = TensorDict(data, batch_size=[2 * obs.batch_size[0]], device=device)
    out_actions = None
    if actions is not None:
        perm, sign = mirrors.action
        out_actions = torch.cat([actions, actions[:, perm] * sign], dim=0)
    return out_obs, out_actions

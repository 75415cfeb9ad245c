"""Randomization events: ``name(ctx, ids, rng, **params)``, applied to the envs ``ids`` when they reset.

Each event writes the per-simulation model fields of its envs (``ctx.model_fields``, from mujoco.batch's
``expand``) and records the sampled value in ``ctx.context`` so the privileged observations can report it.
A disabled event leaves the nominal value (1.0 scales, 0 offsets) recorded.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

TERMS: dict[str, Callable[..., None]] = {}


def term(fn):
    TERMS[fn.__name__] = fn
    return fn


@term
def friction(ctx, ids, rng, range=(0.4, 1.25)) -> None:
    f = rng.uniform(*range, len(ids))
    ctx.model_fields["geom_friction"][ids[:, None], ctx.robot.foot_geom_ids, 0] = f[:, None]
    ctx.context["friction"][ids, 0] = f


@term
def link_masses(ctx, ids, rng, scale=(0.9, 1.1)) -> None:
    """Every link's mass × one factor per env (payloads are added on top by ``payloads``)."""
    s = rng.uniform(*scale, len(ids))
    ctx.mass_scale[ids] = s
    ctx.context["link_mass_scale"][ids, 0] = s


@term
def torso_com(ctx, ids, rng, offset=(-0.03, 0.03)) -> None:
    off = rng.uniform(*offset, (len(ids), 3))
    ctx.model_fields["body_ipos"][ids, ctx.robot.torso_body_id] = ctx.nominal_torso_ipos + off
    ctx.context["torso_com_offset"][ids] = off


@term
def payloads(ctx, ids, rng, hand_kg=(0.0, 1.5), torso_kg=(-1.0, 3.0), probability=0.5) -> None:
    """Hand and torso payloads (kg), present in each env with ``probability``."""
    n = len(ids)
    on = rng.random(n) < probability
    p = np.zeros((n, 3))
    p[:, 0] = rng.uniform(*hand_kg, n)
    p[:, 1] = rng.uniform(*hand_kg, n)
    p[:, 2] = rng.uniform(*torso_kg, n)
    ctx.context["payload"][ids] = p * on[:, None]


@term
def pd_gains(ctx, ids, rng, kp_scale=(0.9, 1.1), kd_scale=(0.9, 1.1)) -> None:
    kp = rng.uniform(*kp_scale, len(ids))
    kd = rng.uniform(*kd_scale, len(ids))
    ctx.context["kp_scale"][ids, 0] = kp
    ctx.context["kd_scale"][ids, 0] = kd


@term
def action_delay(ctx, ids, rng, steps=(0, 1)) -> None:
    ctx.context["action_delay"][ids] = rng.integers(steps[0], steps[1] + 1, len(ids))


@term
def sensor_lag(ctx, ids, rng, steps=(0, 1)) -> None:
    ctx.sensor_lag[ids] = rng.integers(steps[0], steps[1] + 1, len(ids))

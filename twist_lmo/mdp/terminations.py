"""Termination terms: ``name(state, **params) -> (N,) bool``; any true term ends the episode as a failure."""

from __future__ import annotations

from typing import Callable

import numpy as np

from twist_lmo.mdp.state import State

TERMS: dict[str, Callable[..., np.ndarray]] = {}


def term(fn):
    TERMS[fn.__name__] = fn
    return fn


@term
def base_too_low(s: State, min_height: float = 0.45) -> np.ndarray:
    return s.base_pos[:, 2] < min_height


@term
def base_tilted(s: State, max_tilt: float = 0.8) -> np.ndarray:
    """Pelvis tilted more than ``max_tilt`` rad from upright."""
    return s.projected_gravity[:, 2] > -np.cos(max_tilt)

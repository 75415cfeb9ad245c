"""Footsteps: a touchdown counts only after the foot was lifted clear of the ground.

A contact-force threshold alone also fires when a foot that never leaves the ground rocks on its edges (its force
crosses the threshold): the first in-process evaluations counted ~130 "touchdowns" in 10 s for policies whose feet
never rose above 2 mm, while sim2sim, with smoother contact forces at dt 0.001, counted none. Requiring a lift of
STEP_CLEARANCE_M since the last contact makes the count mean steps, the same in the training env and in sim2sim.
"""

from __future__ import annotations

import numpy as np

STEP_CLEARANCE_M = 0.01


def count_steps(contact: np.ndarray, prev_contact: np.ndarray, foot_z: np.ndarray, peak_z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One control step for feet of any shape (..., 2): returns (touchdown: bool, new peak height since lift-off).

    ``peak_z`` is the highest foot height seen since the foot last touched the ground (0 while it is down)."""
    peak = np.maximum(peak_z, foot_z)
    touchdown = contact & ~prev_contact & (peak > STEP_CLEARANCE_M)
    return touchdown, np.where(contact, 0.0, peak)

"""A student actor that estimates what it cannot measure: ``student.estimator`` (docs/student.md).

The teacher stops on its privileged base velocity; the student has only IMU, joints and their history. This
MLPModel regresses the privileged terms named in ``student.estimator.terms`` (default ``base_lin_vel``) from the
normalised policy observation with a small MLP of its own and feeds the estimate, gradient-stopped, to the actor
MLP next to the observation. The estimate is supervised against the privileged values (DAgger adds the loss); the
actor itself still sees only the deployable ``policy`` group, so the export needs nothing new at run time.
"""

from __future__ import annotations

import torch
from rsl_rl.models import MLPModel
from rsl_rl.modules import MLP
from tensordict import TensorDict

from twist_lmo.schema import ObsGroup

ESTIMATE_TARGET = "estimate_target"  # observation group holding the supervision target (never an actor input)


class VelocityEstimatorMLP(MLPModel):
    """MLPModel whose latent is ``[normalised obs, estimator(normalised obs).detach()]``."""

    def __init__(self, obs: TensorDict, obs_groups: dict, obs_set: str, output_dim: int,
                 estimate_dim: int = 3, estimator_dims: tuple[int, ...] | list[int] = (128, 64), **kwargs):
        self.estimate_dim = int(estimate_dim)  # read by _get_latent_dim while MLPModel builds its MLP
        super().__init__(obs, obs_groups, obs_set, output_dim, **kwargs)
        self.estimator = MLP(self.obs_dim, self.estimate_dim, list(estimator_dims), kwargs.get("activation", "elu"))
        self.estimate: torch.Tensor | None = None  # of the last forward pass, with gradients, for estimate_loss

    def _get_latent_dim(self) -> int:
        return self.obs_dim + self.estimate_dim

    def get_latent(self, obs: TensorDict, masks=None, hidden_state=None) -> torch.Tensor:
        z = super().get_latent(obs, masks, hidden_state)
        self.estimate = self.estimator(z)
        return torch.cat([z, self.estimate.detach()], dim=-1)

    def estimate_loss(self, obs: TensorDict) -> torch.Tensor:
        """MSE of the last forward pass's estimate against ``obs[ESTIMATE_TARGET]`` (same batch)."""
        target = obs[ESTIMATE_TARGET]
        if self.estimate is None or self.estimate.shape != target.shape:
            got = None if self.estimate is None else tuple(self.estimate.shape)
            raise RuntimeError(f"estimate {got} vs target '{ESTIMATE_TARGET}' {tuple(target.shape)}: run the model on this batch first")
        return torch.nn.functional.mse_loss(self.estimate, target.detach())

    def as_jit(self):
        raise NotImplementedError("exported through twist_lmo.export.DeployGraph, which carries the estimator")

    as_onnx = as_jit


def target_columns(group: ObsGroup, terms: list[str]) -> list[int]:
    """Columns of the (history-free) privileged group that hold ``terms``, in order; a clear error otherwise."""
    if group.history_length:
        raise ValueError(f"group '{group.name}' has history; the estimator's targets come from its current frame")
    slices = group.slices()
    missing = [t for t in terms if t not in slices]
    if missing:
        raise ValueError(f"student.estimator.terms {missing} are not terms of the '{group.name}' group ({list(slices)})")
    return [c for t in terms for c in range(slices[t].start, slices[t].stop)]

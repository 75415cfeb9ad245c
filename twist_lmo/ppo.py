"""rsl-rl's PPO without the extra actor pass its symmetry extension makes only to log the mirror loss.

With mirror augmentation on and the mirror loss off (the teacher's setup), rsl-rl's ``Symmetry.compute_loss`` runs
the actor once more over each augmented mini-batch, with an autograd graph, for a number that is only logged. The
update's own policy pass has just computed those action means over the same inputs with the same parameters, so
``SymmetryFromPass`` reads them from the actor's distribution instead: the same figure, one actor forward less per
mini-batch (``python -m twist_lmo.bench train`` measures the loop). Every other case is rsl-rl's own code.
"""

from __future__ import annotations

import torch
from rsl_rl.algorithms import PPO
from rsl_rl.extensions import Symmetry


class SymmetryFromPass(Symmetry):
    def compute_loss(self, actor, batch, original_batch_size: int) -> torch.Tensor:
        if self.use_mirror_loss or not self.use_data_augmentation:
            return super().compute_loss(actor, batch, original_batch_size)
        with torch.no_grad():  # logged only: the means of the pass PPO.update made over the augmented batch
            mean = actor.output_mean
            _, mirrored = self.data_augmentation_func(env=self.env, obs=None, actions=mean[:original_batch_size])
            return torch.nn.functional.mse_loss(mean[original_batch_size:], mirrored[original_batch_size:])


class LmoPPO(PPO):
    """rsl-rl's PPO with ``SymmetryFromPass`` as its symmetry extension (``train.runner.algorithm.class_name``)."""

    def __init__(self, actor, critic, storage, symmetry_cfg: dict | None = None, **kwargs):
        super().__init__(actor, critic, storage, symmetry_cfg=symmetry_cfg, **kwargs)
        if self.symmetry is not None:
            self.symmetry = SymmetryFromPass(**symmetry_cfg)

"""LmoPPO logs the mirror loss from the update's own policy pass: the figure rsl-rl's extra pass computes."""

import torch
from rsl_rl.extensions import Symmetry

from twist_lmo import train
from twist_lmo.config import load_config
from twist_lmo.ppo import LmoPPO, SymmetryFromPass
from tiny_runs import ONE_ITERATION as TINY


def test_mirror_loss_from_the_pass_equals_rsl_rls_own():
    cfg = load_config("teacher", TINY)
    assert cfg["train"]["runner"]["algorithm"]["class_name"] == "twist_lmo.ppo:LmoPPO"  # the default teacher's PPO
    runner, _ = train.build_runner(cfg, "ppo_pass", "cpu")
    runner.learn_until_done(1)  # one rollout in the storage, one update made
    alg = runner.alg
    assert isinstance(alg, LmoPPO) and isinstance(alg.symmetry, SymmetryFromPass)
    batch = next(alg.storage.mini_batch_generator(2, 1))
    n = batch.observations.batch_size[0]
    alg.symmetry.augment_batch(batch, n)
    alg.actor(batch.observations, masks=batch.masks, hidden_state=batch.hidden_states[0], stochastic_output=True)
    ours = alg.symmetry.compute_loss(alg.actor, batch, n)
    theirs = Symmetry.compute_loss(alg.symmetry, alg.actor, batch, n)
    assert ours.item() > 0.0  # a barely trained actor is not symmetric: the comparison is not 0 == 0
    torch.testing.assert_close(ours, theirs.detach())

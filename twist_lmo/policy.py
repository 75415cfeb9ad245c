"""Load a trained actor from a run folder, for evaluation, distillation and export.

The actor is rebuilt exactly as rsl-rl built it for training (same class, config, observation groups, sizes
from the saved schema) and its weights loaded from a checkpoint; a schema that disagrees with the env fails
by term name before any step.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from rsl_rl.utils import resolve_class
from tensordict import TensorDict

from twist_lmo.runs import chosen_checkpoint, existing_run, load_checkpoint, load_run_config, load_run_schema
from twist_lmo.schema import ObsSchema


def dummy_observations(schema: ObsSchema, num_envs: int = 1, device: str = "cpu") -> TensorDict:
    return TensorDict(
        {g.name: torch.zeros(num_envs, g.size, device=device) for g in schema.groups}, batch_size=[num_envs], device=device
    )


def build_model(model_cfg: dict, schema: ObsSchema, obs_groups: dict, obs_set: str, output_dim: int, device: str = "cpu"):
    cls, kwargs = resolve_class(model_cfg)
    return cls(dummy_observations(schema, 1, device), obs_groups, obs_set, output_dim, **kwargs).to(device)


@dataclass
class TrainedActor:
    model: torch.nn.Module
    cfg: dict
    schema: ObsSchema
    iteration: int
    run_dir: Path
    checkpoint: Path
    device: str = "cpu"

    @property
    def obs_groups(self) -> list[str]:
        return list(self.cfg["train"]["runner"]["obs_groups"]["actor"])

    @property
    def is_recurrent(self) -> bool:
        return bool(getattr(self.model, "is_recurrent", False))

    @torch.inference_mode()
    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        n = len(next(iter(obs.values())))
        td = TensorDict(
            {k: torch.as_tensor(obs[k], dtype=torch.float32, device=self.device) for k in self.obs_groups},
            batch_size=[n],
            device=self.device,
        )
        return self.model(td).cpu().numpy().astype(np.float64)

    @torch.inference_mode()  # the hidden state was made under inference mode by act()
    def reset(self, dones: np.ndarray) -> None:
        if self.is_recurrent and np.any(dones):
            self.model.reset(torch.as_tensor(dones, device=self.device))


def load_actor(expid_or_dir: str | Path, iteration: int | None = None, device: str = "cpu") -> TrainedActor:
    d = Path(expid_or_dir) if Path(expid_or_dir).is_dir() else existing_run(str(expid_or_dir))
    cfg = load_run_config(d)
    schema = load_run_schema(d)
    ckpt = chosen_checkpoint(d, iteration)  # None: the run's selected checkpoint, else its latest
    data = load_checkpoint(ckpt, map_location=device)
    runner_cfg = cfg["train"]["runner"]
    num_actions = int(schema.meta["num_actions"])
    model = build_model(runner_cfg["actor"], schema, runner_cfg["obs_groups"], "actor", num_actions, device)
    try:
        model.load_state_dict(data["actor_state_dict"])
    except RuntimeError as e:
        raise ValueError(f"checkpoint {ckpt} does not fit the actor described by {d / 'config.yaml'}: {e}") from e
    model.eval()
    return TrainedActor(model, cfg, schema, int(data.get("iter") or 0), d, ckpt, device)

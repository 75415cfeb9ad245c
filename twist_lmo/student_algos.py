"""Student-stage learning algorithms, built on rsl-rl-lib 6.1 by subclassing and by its documented extension points.

- ``PPOWithBC`` (``student.algo=rlbc``): rsl-rl's PPO, unchanged, plus a behaviour-cloning term: the MSE between
  the student's mean action and the teacher's deterministic action on the states of the mini-batch (states the
  student itself visited). The term enters PPO's mini-batch loss through the one auxiliary-loss slot PPO has (the
  object in ``self.symmetry``: ``augment_batch`` is a no-op, ``compute_loss`` returns the BC loss and
  ``mirror_loss_coeff`` carries the scheduled weight), so rsl-rl's update runs as it is. The weight is an explicit
  function of the iteration (``Schedule``), never re-decayed from its own previous value (TWIST's defect).
- ``DAgger`` (``student.algo=dagger``): the student acts, mixed per env and step with the teacher's action with
  probability beta (scheduled); every visited state is labelled with the teacher's action and aggregated into a
  bounded ``AggregatedDataset`` that keeps earlier iterations and prefers failure states (falls, large tracking
  errors) when it must evict; the student is retrained on the aggregate every iteration.
- ``LmoDistillation`` (``student.algo=distill``): rsl-rl's on-policy Distillation, with checkpoints that also carry
  ``actor_state_dict`` (the student) so students of every algorithm load, evaluate and export the same way.

The teacher's labels reach the algorithms as an observation group (``teacher_action``) added by the student env
(twist_lmo.student.StudentVecEnv); the student actor never sees it (its obs groups are checked to be ``[policy]``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.nn as nn
from rsl_rl.algorithms import PPO, Distillation
from rsl_rl.env import VecEnv
from rsl_rl.models import MLPModel
from rsl_rl.utils import resolve_class, resolve_obs_groups, resolve_optimizer, split_and_pad_trajectories, unpad_trajectories
from tensordict import TensorDict

from twist_lmo.config import ConfigError
from twist_lmo.estimator import ESTIMATE_TARGET
from twist_lmo.files import atomic_write_bytes
from twist_lmo.mdp.symmetry import mirror_augment

TEACHER_ACTION = "teacher_action"
SHAPES = ("constant", "linear", "cosine")


# ----------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Schedule:
    """A value as an explicit function of the learning iteration: ``start`` for ``hold_iterations``, then
    ``shape`` (constant | linear | cosine) from ``start`` to ``floor`` over ``decay_iterations``, then ``floor``."""

    start: float
    floor: float = 0.0
    hold_iterations: int = 0
    decay_iterations: int = 0
    shape: str = "constant"

    @classmethod
    def from_cfg(cls, cfg: dict, key: str, lo: float = 0.0, hi: float | None = None) -> "Schedule":
        if not isinstance(cfg, dict):
            raise ConfigError(f"config key '{key}' must be a mapping (start, floor, hold_iterations, decay_iterations, shape)")
        unknown = set(cfg) - {"start", "floor", "hold_iterations", "decay_iterations", "shape"}
        if unknown:
            raise ConfigError(f"config key '{key}' has unknown keys {sorted(unknown)}")
        if "start" not in cfg:
            raise ConfigError(f"config key '{key}.start' is required")
        s = cls(
            float(cfg["start"]),
            float(cfg.get("floor", 0.0)),
            int(cfg.get("hold_iterations", 0)),
            int(cfg.get("decay_iterations", 0)),
            str(cfg.get("shape", "constant")),
        )
        if s.shape not in SHAPES:
            raise ConfigError(f"config key '{key}.shape' must be one of {SHAPES}, got {s.shape!r}")
        for name in ("start", "floor"):
            v = getattr(s, name)
            if v < lo or (hi is not None and v > hi):
                raise ConfigError(f"config key '{key}.{name}' = {v} must lie within [{lo}, {hi if hi is not None else 'inf'}]")
        if s.hold_iterations < 0 or s.decay_iterations < 0:
            raise ConfigError(f"config keys '{key}.hold_iterations' and '{key}.decay_iterations' must be >= 0")
        return s

    def __call__(self, iteration: int) -> float:
        if self.shape == "constant" or iteration < self.hold_iterations:
            return self.start
        if self.decay_iterations == 0:
            return self.floor
        p = min((iteration - self.hold_iterations) / self.decay_iterations, 1.0)
        if self.shape == "linear":
            return self.start + (self.floor - self.start) * p
        return self.floor + (self.start - self.floor) * 0.5 * (1.0 + math.cos(math.pi * p))

    def describe(self) -> str:
        if self.shape == "constant":
            return f"constant {self.start:g}"
        return (
            f"{self.start:g} for {self.hold_iterations} it, then {self.shape} to {self.floor:g} over "
            f"{self.decay_iterations} it"
        )


def _mse(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    if pred.shape != target.shape:  # mse_loss would broadcast silently
        raise RuntimeError(f"student predictions {tuple(pred.shape)} vs teacher labels {tuple(target.shape)}")
    return nn.functional.mse_loss(pred, target)


# ----------------------------------------------------------------------------------------------------------------
class BehaviourCloningLoss:
    """Sits in PPO's auxiliary-loss slot (``PPO.symmetry``); PPO adds ``mirror_loss_coeff * compute_loss(...)``."""

    use_data_augmentation = False
    use_mirror_loss = True

    def __init__(self, label_group: str = TEACHER_ACTION):
        self.label_group = label_group
        self.mirror_loss_coeff = 0.0

    def augment_batch(self, batch, original_batch_size: int) -> None:
        """No augmentation: the batch stays as rsl-rl built it."""

    def compute_loss(self, actor: MLPModel, batch, original_batch_size: int) -> torch.Tensor:
        # PPO has just run the actor on this mini-batch: its distribution holds the student's mean actions, with
        # gradients ([B, A] for an MLP; [T, envs, A] for a recurrent actor, trajectories already unpadded).
        mean = actor.output_mean
        target = batch.observations[self.label_group]
        if batch.masks is not None:
            target = unpad_trajectories(target, batch.masks)
        return _mse(mean, target.detach())


class PPOWithBC(PPO):
    """PPO on the task reward + ``w(it) * MSE(student mean action, teacher action)`` on the student's states."""

    def __init__(self, actor, critic, storage, bc: dict | None = None, label_group: str = TEACHER_ACTION, **kwargs):
        if kwargs.get("symmetry_cfg"):
            raise ConfigError("PPOWithBC uses PPO's auxiliary-loss slot for the BC term; symmetry_cfg cannot be combined with it")
        super().__init__(actor, critic, storage, **kwargs)
        self.bc_schedule = Schedule.from_cfg(bc or {"start": 0.0}, "student.bc")
        self.bc = BehaviourCloningLoss(label_group)
        self.symmetry = self.bc  # type: ignore[assignment]  (the documented auxiliary-loss hook of rsl-rl's PPO)
        self.iteration = 0  # learning iteration of the next update (the runner sets it on resume)

    def update(self) -> tuple[dict[str, float], dict[str, float]]:
        weight = self.bc_schedule(self.iteration)
        self.bc.mirror_loss_coeff = weight
        loss_dict, stats_dict = super().update()
        loss_dict["bc"] = loss_dict.pop("symmetry")
        stats_dict["Student/bc_weight"] = weight
        self.iteration += 1
        return loss_dict, stats_dict


# ----------------------------------------------------------------------------------------------------------------
class LmoDistillation(Distillation):
    """rsl-rl's Distillation; checkpoints also carry the student as ``actor_state_dict`` (load_actor, eval, export)."""

    @property
    def actor(self) -> MLPModel:
        return self.student

    def save(self) -> dict:
        saved = super().save()
        saved["actor_state_dict"] = saved["student_state_dict"]
        return saved

    def load(self, loaded_dict: dict, load_cfg: dict | None, strict: bool) -> bool:
        if load_cfg is None and "student_state_dict" in loaded_dict:
            load_cfg = self.get_default_load_cfg()  # our own checkpoint: resume, even though actor_state_dict exists
        return super().load(loaded_dict, load_cfg, strict)

    def load_teacher(self, actor_state_dict: dict) -> None:
        self._raw_teacher.load_state_dict(actor_state_dict, strict=True)
        self.teacher_loaded = True


# ----------------------------------------------------------------------------------------------------------------
def _hidden_tuple(h) -> tuple[torch.Tensor, ...] | None:
    if h is None:
        return None
    return tuple(h) if isinstance(h, (tuple, list)) else (h,)


class AggregatedDataset:
    """DAgger's aggregate: rollout segments (one env × ``seg_len`` steps) of student observations, teacher labels,
    episode ends and failure flags, bounded to ``capacity`` segments.

    Adding beyond the bound evicts old segments in this order: failure segments beyond ``keep_failure_fraction`` of
    the capacity (oldest first), then segments without failure states (at random, so every earlier iteration keeps a
    share), then the protected failure segments (oldest first). Failures are kept preferentially but hold at most
    that share against new data. (With non-failure segments always evicted first, s11's aggregate was 88 % failure
    segments while 3 % of its rollout steps failed.) Recurrent students also store the actor's hidden
    state at each segment's first step (R2D2's "stored state"); after an episode end inside a segment it is zero.
    """

    def __init__(
        self,
        obs_shapes: dict[str, int],
        action_dim: int,
        seg_len: int,
        capacity_samples: int,
        max_mb: float,
        keep_failure_fraction: float,
        hidden_shapes: list[tuple[int, int]] | None = None,
        device: str = "cpu",
        seed: int = 0,
    ):
        self.obs_shapes = dict(obs_shapes)
        self.action_dim = int(action_dim)
        self.seg_len = int(seg_len)
        self.hidden_shapes = hidden_shapes
        self.device = device
        floats = seg_len * (sum(obs_shapes.values()) + action_dim) + sum(layers * h for layers, h in (hidden_shapes or []))
        bytes_per_seg = 4 * floats + 2 * seg_len
        by_mb = int(max_mb * 2**20 // bytes_per_seg) if max_mb else 1 << 62
        self.capacity = max(1, min(int(capacity_samples) // seg_len, by_mb))
        self.keep_failure_fraction = float(keep_failure_fraction)
        self.generator = torch.Generator(device="cpu").manual_seed(int(seed))
        c, t = self.capacity, self.seg_len
        self.obs = TensorDict({k: torch.zeros(c, t, d, device=device) for k, d in obs_shapes.items()}, batch_size=[c, t], device=device)
        self.labels = torch.zeros(c, t, action_dim, device=device)
        self.dones = torch.zeros(c, t, dtype=torch.bool, device=device)
        self.failure = torch.zeros(c, t, dtype=torch.bool, device=device)
        self.iteration = torch.full((c,), -1, dtype=torch.long, device=device)
        self.hidden = [torch.zeros(c, layers, h, device=device) for layers, h in hidden_shapes] if hidden_shapes else None
        self.size = 0
        self.evicted_total = 0

    @property
    def num_samples(self) -> int:
        return self.size * self.seg_len

    @property
    def capacity_samples(self) -> int:
        return self.capacity * self.seg_len

    def segment_failure(self) -> torch.Tensor:
        return self.failure[: self.size].any(1)

    def _randperm(self, n: int) -> torch.Tensor:
        return torch.randperm(n, generator=self.generator).to(self.device)

    def eviction_order(self) -> torch.Tensor:
        """Indices of stored segments, first to be evicted first."""
        fail = self.segment_failure()
        it = self.iteration[: self.size]
        non_fail = torch.nonzero(~fail).flatten()
        non_fail = non_fail[self._randperm(len(non_fail))]
        fail_idx = torch.nonzero(fail).flatten()
        # newest failures first (random among equals), so the budget protects the most recent ones
        fail_idx = fail_idx[self._randperm(len(fail_idx))]
        fail_idx = fail_idx[torch.argsort(-it[fail_idx], stable=True)]
        budget = int(self.keep_failure_fraction * self.capacity)
        protected, excess = fail_idx[:budget], fail_idx[budget:]
        oldest_first = lambda idx: idx.flip(0)  # noqa: E731 (fail_idx is newest first)
        return torch.cat([oldest_first(excess), non_fail, oldest_first(protected)])

    def add(
        self,
        obs: TensorDict,
        labels: torch.Tensor,
        dones: torch.Tensor,
        failure: torch.Tensor,
        iteration: int,
        hidden0: tuple[torch.Tensor, ...] | None = None,
    ) -> int:
        """Add one rollout: ``obs`` [T, N] (the actor's groups), ``labels`` [T, N, A], ``dones``/``failure`` [T, N],
        ``hidden0`` per RNN state tensor [layers, N, H]. Returns how many stored segments were evicted."""
        t, n = labels.shape[0], labels.shape[1]
        if t != self.seg_len:
            raise ValueError(f"rollout of {t} steps does not fit segments of {self.seg_len}")
        new_obs = _time_last(obs, n, t)
        new_labels, new_dones, new_fail = labels.transpose(0, 1), dones.transpose(0, 1).bool(), failure.transpose(0, 1).bool()
        pick = torch.arange(n, device=self.device)
        if n >= self.capacity:  # a rollout alone fills the dataset: keep its failure segments first
            pick = pick[self._randperm(n)]
            pick = pick[torch.argsort((~new_fail.any(1)[pick]).to(torch.int8), stable=True)][: self.capacity]
            slots = torch.arange(self.capacity, device=self.device)
            evicted, self.size = self.size, self.capacity
        else:
            n_free = min(self.capacity - self.size, n)
            evicted = n - n_free
            slots = torch.arange(self.size, self.size + n_free, device=self.device)
            if evicted:
                slots = torch.cat([slots, self.eviction_order()[:evicted]])
            self.size += n_free
        self.obs[slots] = new_obs[pick]
        self.labels[slots] = new_labels[pick]
        self.dones[slots] = new_dones[pick]
        self.failure[slots] = new_fail[pick]
        self.iteration[slots] = int(iteration)
        if self.hidden is not None:
            for i, buf in enumerate(self.hidden):
                buf[slots] = hidden0[i].transpose(0, 1)[pick] if hidden0 is not None else 0.0
        self.evicted_total += evicted
        return evicted

    def sample_steps(self, batch_size: int) -> tuple[TensorDict, torch.Tensor]:
        """Random (segment, step) samples, flat: obs [B], labels [B, A]."""
        idx = torch.randint(0, self.num_samples, (batch_size,), generator=self.generator).to(self.device)
        seg, step = idx // self.seg_len, idx % self.seg_len
        return self.obs[seg, step], self.labels[seg, step]

    def sample_segments(self, num_segments: int):
        """Random whole segments, time first: obs [T, B], labels [T, B, A], dones [T, B], hidden0 per state [L, B, H]."""
        seg = torch.randint(0, self.size, (num_segments,), generator=self.generator).to(self.device)
        hidden = [h[seg].transpose(0, 1).contiguous() for h in self.hidden] if self.hidden is not None else None
        obs = TensorDict(
            {k: v[seg].transpose(0, 1) for k, v in self.obs.items()}, batch_size=[self.seg_len, num_segments], device=self.device
        )
        return obs, self.labels[seg].transpose(0, 1), self.dones[seg].transpose(0, 1), hidden

    def state_dict(self) -> dict:
        s = self.size
        out = {
            "capacity": self.capacity,
            "seg_len": self.seg_len,
            "size": s,
            "obs": {k: v[:s].clone() for k, v in self.obs.items()},
            "labels": self.labels[:s].clone(),
            "dones": self.dones[:s].clone(),
            "failure": self.failure[:s].clone(),
            "iteration": self.iteration[:s].clone(),
            "evicted_total": self.evicted_total,
        }
        if self.hidden is not None:
            out["hidden"] = [h[:s].clone() for h in self.hidden]
        return out

    def load_state_dict(self, d: dict) -> None:
        if d["seg_len"] != self.seg_len or set(d["obs"]) != set(self.obs_shapes):
            raise ValueError("saved DAgger dataset does not fit this run (segment length or observation groups differ)")
        s = min(int(d["size"]), self.capacity)
        for k in self.obs_shapes:
            if d["obs"][k].shape[-1] != self.obs_shapes[k]:
                raise ValueError(f"saved DAgger dataset: group '{k}' has size {d['obs'][k].shape[-1]}, expected {self.obs_shapes[k]}")
        # newest segments first when the saved dataset is larger than this capacity
        order = torch.argsort(-d["iteration"], stable=True)[:s]
        self.obs[:s] = TensorDict({k: v[order] for k, v in d["obs"].items()}, batch_size=[s, self.seg_len])
        self.labels[:s], self.dones[:s], self.failure[:s] = d["labels"][order], d["dones"][order], d["failure"][order]
        self.iteration[:s] = d["iteration"][order]
        if self.hidden is not None and "hidden" in d:
            for buf, h in zip(self.hidden, d["hidden"]):
                buf[:s] = h[order]
        self.size = s
        self.evicted_total = int(d.get("evicted_total", 0))


def _time_last(obs: TensorDict, n: int, t: int) -> TensorDict:
    """[T, N] → [N, T] (per group; avoids lazy TensorDict views)."""
    return TensorDict({k: v.transpose(0, 1) for k, v in obs.items()}, batch_size=[n, t], device=obs.device)


def failure_flags(
    fell: torch.Tensor, dones: torch.Tensor, tracking_error: torch.Tensor | None, lookback: int, limits: torch.Tensor | None
) -> torch.Tensor:
    """[T, N] failure states of a rollout: the ``lookback`` steps up to a fall (same episode) and the steps whose
    smoothed tracking error exceeds ``limits`` (per component)."""
    t_len, n = fell.shape
    out = torch.zeros(t_len, n, dtype=torch.bool, device=fell.device)
    steps_to_fall = torch.full((n,), 1 << 30, dtype=torch.long, device=fell.device)
    for t in reversed(range(t_len)):
        # a done at t ends the episode: a fall later in the rollout belongs to another episode
        steps_to_fall = torch.where(dones[t], torch.full_like(steps_to_fall, 1 << 30), steps_to_fall + 1)
        steps_to_fall = torch.where(fell[t], torch.zeros_like(steps_to_fall), steps_to_fall)
        out[t] = steps_to_fall < lookback
    if tracking_error is not None and limits is not None:
        out |= (tracking_error > limits).any(-1)
    return out


class DAgger:
    """DAgger with an aggregated, bounded dataset (Ross et al. 2011), for rsl-rl's OnPolicyRunner loop."""

    def __init__(
        self,
        actor: MLPModel,
        num_envs: int,
        num_steps: int,
        obs: TensorDict,
        num_actions: int,
        beta: dict | None = None,
        dataset_size: int = 200_000,
        dataset_max_mb: float = 512.0,
        num_updates: int = 40,
        mini_batch_size: int = 4096,
        learning_rate: float = 1e-3,
        max_grad_norm: float | None = 1.0,
        optimizer: str = "adam",
        failure: dict | None = None,
        label_group: str = TEACHER_ACTION,
        estimator_weight: float = 0.0,
        mirror=None,
        seed: int = 0,
        device: str = "cpu",
        multi_gpu_cfg: dict | None = None,
    ):
        if multi_gpu_cfg is not None:
            raise ConfigError("student.algo=dagger does not support multi-GPU training")
        self.device = device
        self.actor = actor.to(device)
        self.label_group = label_group
        self.num_envs, self.num_steps, self.num_actions = int(num_envs), int(num_steps), int(num_actions)
        self.beta_schedule = Schedule.from_cfg(beta or {"start": 0.0}, "student.dagger.beta", 0.0, 1.0)
        self.num_updates = int(num_updates)
        self.mini_batch_size = int(mini_batch_size)
        self.learning_rate = float(learning_rate)
        self.max_grad_norm = max_grad_norm
        self.optimizer = resolve_optimizer(optimizer)(self.actor.parameters(), lr=self.learning_rate)  # type: ignore
        f = dict(failure or {})
        self.fall_lookback = int(f.get("fall_lookback_steps", 25))
        lim = [f.get("max_lin_vel_error"), f.get("max_yaw_rate_error"), f.get("max_height_error")]
        self.error_limits = torch.tensor([float("inf") if v is None else float(v) for v in lim], device=device)
        self.groups = list(actor.obs_groups)
        self.mirror = mirror  # (obs, labels) -> both with their left-right mirror images appended (mdp.symmetry)
        self.estimates = hasattr(actor, "estimate_loss")  # twist_lmo.estimator: its target is aggregated too
        self.estimator_weight = float(estimator_weight)
        if self.estimates:
            if ESTIMATE_TARGET not in obs.keys():
                raise ConfigError(f"the student's actor estimates privileged terms but the env provides no '{ESTIMATE_TARGET}' group")
            self.groups.append(ESTIMATE_TARGET)
        obs_shapes = {g: int(obs[g].shape[-1]) for g in self.groups}
        self.is_recurrent = bool(actor.is_recurrent)
        hidden_shapes = None
        if self.is_recurrent:
            rnn = actor.rnn.rnn
            n_states = 2 if isinstance(rnn, nn.LSTM) else 1
            hidden_shapes = [(rnn.num_layers, rnn.hidden_size)] * n_states
        self.dataset = AggregatedDataset(
            obs_shapes, num_actions, num_steps, dataset_size, dataset_max_mb, float(f.get("keep_fraction", 0.5)),
            hidden_shapes, device, seed,
        )
        self.generator = torch.Generator(device="cpu").manual_seed(int(seed) + 1)
        t, n = self.num_steps, self.num_envs
        self.buf_obs = TensorDict(
            {g: torch.zeros(t, n, d, device=device) for g, d in obs_shapes.items()}, batch_size=[t, n], device=device
        )
        self.buf_labels = torch.zeros(t, n, num_actions, device=device)
        self.buf_dones = torch.zeros(t, n, dtype=torch.bool, device=device)
        self.buf_fell = torch.zeros(t, n, dtype=torch.bool, device=device)
        self.buf_err = torch.zeros(t, n, 3, device=device)
        self.buf_mix = torch.zeros(t, n, dtype=torch.bool, device=device)
        self.buf_hidden0 = [torch.zeros(layers, n, h, device=device) for layers, h in hidden_shapes] if hidden_shapes else None
        self.step = 0
        self.iteration = 0  # learning iteration of the current rollout / next update (the runner sets it on resume)

    # --- rollout -------------------------------------------------------------------------------------------------
    @property
    def beta(self) -> float:
        return self.beta_schedule(self.iteration)

    def act(self, obs: TensorDict) -> torch.Tensor:
        if self.step == 0 and self.buf_hidden0 is not None:
            h = _hidden_tuple(self.actor.get_hidden_state())
            for i, buf in enumerate(self.buf_hidden0):
                if h is None:
                    buf.zero_()
                else:
                    buf.copy_(h[i])
        student = self.actor(obs)  # deterministic (the distribution's mean)
        teacher = obs[self.label_group]
        mix = torch.rand(self.num_envs, generator=self.generator).to(self.device) < self.beta
        self.buf_obs[self.step].copy_(obs.select(*self.groups))
        self.buf_labels[self.step].copy_(teacher)
        self.buf_mix[self.step].copy_(mix)
        return torch.where(mix.unsqueeze(-1), teacher, student)

    def process_env_step(self, obs: TensorDict, rewards: torch.Tensor, dones: torch.Tensor, extras: dict) -> dict:
        d = dones.view(-1).bool()
        time_outs = extras.get("time_outs")
        fell = d & ~time_outs.to(self.device).view(-1).bool() if time_outs is not None else d
        self.buf_dones[self.step].copy_(d)
        self.buf_fell[self.step].copy_(fell)
        err = extras.get("tracking_error")
        self.buf_err[self.step].copy_(err.to(self.device) if err is not None else torch.zeros_like(self.buf_err[0]))
        self.step += 1
        self.actor.reset(dones)
        return {"Training/mean_reward": rewards}

    def compute_returns(self, obs: TensorDict) -> None:
        """No returns: DAgger learns from labels only."""

    # --- learning ------------------------------------------------------------------------------------------------
    def _loss_on_steps(self) -> tuple[torch.Tensor, torch.Tensor | None]:
        obs, labels = self.dataset.sample_steps(self.mini_batch_size)
        if self.mirror is not None:
            obs, labels = self.mirror(obs, labels)
        behaviour = _mse(self.actor(obs), labels)
        return behaviour, self.actor.estimate_loss(obs) if self.estimates else None

    def _loss_on_segments(self) -> tuple[torch.Tensor, None]:
        num = max(1, self.mini_batch_size // self.dataset.seg_len)
        obs, labels, dones, hidden0 = self.dataset.sample_segments(num)
        padded, masks = split_and_pad_trajectories(obs, dones.unsqueeze(-1))
        # hidden state of every trajectory start (env-major, time order, as split_and_pad_trajectories orders them):
        # the stored state at the segment's first step, zero after an episode end
        starts = torch.zeros_like(dones)
        starts[0] = True
        starts[1:] = dones[:-1]
        states = []
        for h0 in hidden0:  # [L, B, H]
            full = h0.new_zeros(h0.shape[0], h0.shape[1], dones.shape[0], h0.shape[2])  # [L, B, T, H]
            full[:, :, 0] = h0
            states.append(full.permute(1, 2, 0, 3)[starts.transpose(0, 1)].transpose(0, 1).contiguous())
        hidden = states[0] if len(states) == 1 else tuple(states)
        pred = self.actor(padded, masks=masks, hidden_state=hidden)  # [T, B, A] (unpadded by the RNN)
        return _mse(pred, labels), None

    def update(self) -> tuple[dict[str, float], dict[str, float]]:
        if self.step != self.num_steps:
            raise RuntimeError(f"DAgger.update after {self.step} of {self.num_steps} rollout steps")
        failure = failure_flags(self.buf_fell, self.buf_dones, self.buf_err, self.fall_lookback, self.error_limits)
        hidden0 = tuple(h.clone() for h in self.buf_hidden0) if self.buf_hidden0 is not None else None
        evicted = self.dataset.add(self.buf_obs.clone(), self.buf_labels.clone(), self.buf_dones.clone(), failure, self.iteration, hidden0)
        self.actor.update_normalization(self.buf_obs.flatten(0, 1))  # type: ignore[arg-type]
        total = total_estimate = 0.0
        for _ in range(self.num_updates):
            loss, estimate = self._loss_on_segments() if self.is_recurrent else self._loss_on_steps()
            total += loss.item()
            if estimate is not None:
                total_estimate += estimate.item()
                loss = loss + self.estimator_weight * estimate
            self.optimizer.zero_grad()
            loss.backward()
            if self.max_grad_norm:
                nn.utils.clip_grad_norm_(self.actor.parameters(), self.max_grad_norm)
            self.optimizer.step()
        stats = {
            "Student/beta": self.beta,
            "Student/dataset_samples": float(self.dataset.num_samples),
            "Student/dataset_failure_share": float(self.dataset.segment_failure().float().mean().item()) if self.dataset.size else 0.0,
            "Student/rollout_failure_share": float(failure.float().mean().item()),
            "Student/teacher_action_share": float(self.buf_mix.float().mean().item()),
            "Student/evicted_segments": float(evicted),
            "Optimizer/learning_rate": self.learning_rate,
        }
        self.step = 0
        self.iteration += 1
        losses = {"behavior": total / max(self.num_updates, 1)}
        if self.estimates:
            losses["estimate"] = total_estimate / max(self.num_updates, 1)
        return losses, stats

    # --- rsl-rl runner interface ---------------------------------------------------------------------------------
    def train_mode(self) -> None:
        self.actor.train()

    def eval_mode(self) -> None:
        self.actor.eval()

    def get_policy(self) -> MLPModel:
        return self.actor

    def save(self) -> dict:
        return {"actor_state_dict": self.actor.state_dict(), "optimizer_state_dict": self.optimizer.state_dict()}

    def get_default_load_cfg(self) -> dict:
        return {"actor": True, "optimizer": True, "iteration": True}

    def load(self, loaded_dict: dict, load_cfg: dict | None, strict: bool) -> bool:
        load_cfg = load_cfg or self.get_default_load_cfg()
        if load_cfg.get("actor"):
            self.actor.load_state_dict(loaded_dict["actor_state_dict"], strict=strict)
        if load_cfg.get("optimizer") and "optimizer_state_dict" in loaded_dict:
            self.optimizer.load_state_dict(loaded_dict["optimizer_state_dict"])
        return bool(load_cfg.get("iteration", False))

    def save_dataset(self, path: Path) -> None:
        state = self.dataset.state_dict()
        atomic_write_bytes(Path(path), lambda f: torch.save(state, f))

    def load_dataset(self, path: Path) -> None:
        self.dataset.load_state_dict(torch.load(path, map_location=self.device, weights_only=False))

    @staticmethod
    def construct_algorithm(obs: TensorDict, env: VecEnv, cfg: dict, device: str) -> "DAgger":
        alg_class, alg_cfg = resolve_class(cfg["algorithm"])
        actor_class, actor_cfg = resolve_class(cfg["actor"])
        cfg["obs_groups"] = resolve_obs_groups(obs, cfg["obs_groups"], ["actor"])
        actor = actor_class(obs, cfg["obs_groups"], "actor", env.num_actions, **actor_cfg).to(device)
        print(f"Student Model: {actor}")
        if alg_cfg.pop("mirror", False):  # (student.dagger_mirror: MLP students without the estimator only)
            alg_cfg["mirror"] = lambda o, a: mirror_augment(env, o, a)
        return alg_class(
            actor, env.num_envs, cfg["num_steps_per_env"], obs, env.num_actions,
            device=device, multi_gpu_cfg=cfg.get("multi_gpu"), **alg_cfg,
        )

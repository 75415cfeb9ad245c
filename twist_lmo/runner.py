"""rsl-rl's OnPolicyRunner, extended for twist_lmo runs (by subclassing; rsl-rl's loop is used as it is):

- checkpoints written atomically;
- one console line per iteration and a CSV of per-iteration figures (the rsl-rl block goes to TensorBoard only);
- a wall-clock limit (``train.max_minutes``), checked every iteration, that saves and stops cleanly;
- an optional end-of-run anneal of PPO's target KL (``train.kl_anneal``), which lowers the adaptive learning rate;
- the curriculum (curriculum.py) moved once per iteration (and saved with each checkpoint), periodic callbacks
  (suite evaluation).
"""

from __future__ import annotations

import contextlib
import csv
import io
import statistics
import time
from pathlib import Path
from typing import Callable

import torch
from rsl_rl.runners import OnPolicyRunner
from rsl_rl.utils.logger import Logger

from twist_lmo.config import ConfigError, require_positive
from twist_lmo.runs import save_checkpoint


class StopTraining(Exception):
    """Raised once the iteration is logged to end ``learn`` after a checkpoint was written."""


RUN_COLUMNS = ("iteration", "elapsed_s", "env_steps", "steps_per_s", "mean_return", "mean_episode_length", "fell")


class CompactLogger(Logger):
    """rsl-rl's Logger with its console block replaced by one line and a CSV row per iteration."""

    def configure(
        self, csv_path: Path, term_names: list[str], clock: Callable[[], tuple[float, float]], curriculum: Callable[[], dict[str, float]]
    ) -> None:
        self.csv_path = csv_path
        self.term_names = term_names
        self.clock = clock  # () -> (elapsed_s, limit_s)
        self.stop_after_log: str | None = None  # set by the runner's callback: the reason to stop once this iteration is logged
        self.curriculum = curriculum  # () -> tracking ratios, assist and disturbance of the iteration
        self.columns = list(RUN_COLUMNS) + list(curriculum())
        self.columns += [f"rew_{t}" for t in term_names]
        if csv_path.exists():  # a resumed run keeps its file's columns (runs saved before a column existed lack it)
            with open(csv_path, newline="") as f:
                self.columns = next(csv.reader(f), self.columns)
        else:
            with open(csv_path, "w", newline="") as f:
                csv.writer(f).writerow(self.columns)

    def _extras_means(self) -> dict[str, float]:
        sums: dict[str, list[float]] = {}
        for ep in self.ep_extras:
            for k, v in ep.items():
                sums.setdefault(k, []).append(float(v))
        return {k: sum(v) / len(v) for k, v in sums.items()}

    def log(self, it, start_it, total_it, collect_time, learn_time, loss_dict, stats_dict, **kw) -> None:
        self._log_iteration(it, start_it, total_it, collect_time, learn_time, loss_dict, stats_dict, **kw)
        if self.stop_after_log:
            raise StopTraining(self.stop_after_log)

    def _log_iteration(self, it, start_it, total_it, collect_time, learn_time, loss_dict, stats_dict, **kw) -> None:
        extras = self._extras_means()
        with contextlib.redirect_stdout(io.StringIO()):
            super().log(it, start_it, total_it, collect_time, learn_time, loss_dict, stats_dict, **kw)
        if self.writer is None:
            return
        steps = self.cfg["num_steps_per_env"] * self.num_envs
        rew = self.step_buffers.get("Training/mean_reward")
        mean_ret = statistics.mean(rew) if rew else float("nan")
        mean_len = statistics.mean(self.length_buffer) if self.length_buffer else float("nan")
        fps = steps / max(collect_time + learn_time, 1e-9)
        elapsed, limit = self.clock()
        eta = max(limit - elapsed, 0.0)
        terms = {t: extras.get(f"Episode_Reward/{t}", float("nan")) for t in self.term_names}
        main = sorted(terms.items(), key=lambda kv: -abs(kv[1]) if kv[1] == kv[1] else 0)[:3]
        cur = self.curriculum()
        for k, v in cur.items():
            self.writer.add_scalar(f"Curriculum/{k}", v, it)
        print(
            f"it {it:5d} | {fps:7.0f} steps/s | return {mean_ret:8.2f} | ep len {mean_len:6.1f} | fell {extras.get('Episode_Termination/fell', float('nan')):.2f} | "
            + f"track lin {cur['tracking_lin']:+.2f} yaw {cur['tracking_yaw']:+.2f} falls {cur['fall_rate']:.2f} assist {cur['assist']:.2f} dist {cur['disturbance']:.2f} "
            + f"squat err {cur['squat_height_error']:.3f} x{cur['squat_boost']:.1f} | "
            + " ".join(f"{k} {v:+.3f}" for k, v in main)
            + f" | {elapsed / 60:5.1f} min, ETA {eta / 60:4.1f} min",
            flush=True,
        )
        row = dict(zip(RUN_COLUMNS, [it, round(elapsed, 1), self.tot_timesteps, round(fps), mean_ret, mean_len,
                                     extras.get("Episode_Termination/fell", "")]))
        row.update(cur)
        row.update({f"rew_{t}": terms[t] for t in self.term_names})
        with open(self.csv_path, "a", newline="") as f:
            csv.DictWriter(f, self.columns, restval="", extrasaction="ignore").writerow(row)


def annealed_desired_kl(desired_kl: float, anneal: dict | None, progress: float) -> float:
    """PPO's target KL at this point of the run: as configured until ``anneal['from']``, then linear down to
    ``anneal['desired_kl']`` at the end. The adaptive schedule follows it with a smaller learning rate, so a run
    that stops on the clock ends with small policy steps instead of wherever its last large one left it."""
    if not anneal or progress <= anneal["from"]:
        return desired_kl
    share = min((progress - anneal["from"]) / (1.0 - anneal["from"]), 1.0)
    return desired_kl + (anneal["desired_kl"] - desired_kl) * share


def require_kl_anneal(anneal, algorithm_cfg: dict) -> dict | None:
    """``train.kl_anneal``: null, or {from: progress in [0, 1), desired_kl: > 0} for an algorithm configured with
    PPO's adaptive schedule. Reads the config, not the built algorithm, so the stages can call it before they write
    the run folder."""
    if anneal is None:
        return None
    if not (isinstance(anneal, dict) and set(anneal) == {"from", "desired_kl"}):
        raise ConfigError(f"config key 'train.kl_anneal' must be null or {{from, desired_kl}}, got {anneal!r}")
    start = anneal["from"]
    if not (isinstance(start, (int, float)) and 0.0 <= start < 1.0):
        raise ConfigError(f"config key 'train.kl_anneal.from' must be a share of the run in [0, 1), got {start!r}")
    require_positive({"train": {"kl_anneal": anneal}}, "train.kl_anneal.desired_kl")
    if algorithm_cfg.get("schedule") != "adaptive" or algorithm_cfg.get("desired_kl") is None:
        raise ConfigError(
            f"config key 'train.kl_anneal' needs PPO's adaptive learning-rate schedule with a desired_kl "
            f"(train.runner.algorithm.schedule=adaptive); {algorithm_cfg.get('class_name')} is configured without one"
        )
    return {"from": float(start), "desired_kl": float(anneal["desired_kl"])}


class LmoRunner(OnPolicyRunner):
    def __init__(self, env, train_cfg: dict, log_dir: str, device: str, term_names: list[str], max_minutes: float | None,
                 kl_anneal: dict | None = None):
        """``kl_anneal``: what require_kl_anneal returned for this config (the stages check it before they write the
        run folder)."""
        super().__init__(env, train_cfg, log_dir=log_dir, device=device)
        self.kl_anneal = kl_anneal
        self.configured_desired_kl = getattr(self.alg, "desired_kl", None)  # the value the anneal starts from
        self.max_seconds = None if not max_minutes else float(max_minutes) * 60.0
        self.elapsed_before = 0.0  # training seconds spent in earlier (resumed) sessions
        self.session_start = time.monotonic()
        self.logger.__class__ = CompactLogger  # the Logger built by OnPolicyRunner, with our console/CSV output
        self.logger.configure(Path(log_dir) / "progress.csv", term_names, self.clock, env.env.training_stats)
        self.iteration_callbacks.append(LmoRunner._after_iteration)
        self.periodic: list[tuple[int, Callable[["LmoRunner", int], None]]] = []
        self.total_iterations = 1  # set by learn_until_done: the curriculum's clock when there is no time limit

    def clock(self) -> tuple[float, float]:
        elapsed = self.elapsed_before + time.monotonic() - self.session_start
        return elapsed, self.max_seconds or float("inf")

    def save(self, path: str, infos: dict | None = None) -> None:
        saved = self.alg.save()
        saved["iter"] = self.current_learning_iteration
        saved["infos"] = {**(infos or {}), "elapsed_s": self.clock()[0], "env_steps": self.logger.tot_timesteps,
                          "curriculum_level": self.env.env.curriculum.level}
        save_checkpoint(saved, Path(path))

    def load(self, path: str, load_cfg: dict | None = None, strict: bool = True, map_location: str | None = None) -> dict:
        infos = super().load(path, load_cfg, strict, map_location) or {}
        self.elapsed_before = float(infos.get("elapsed_s", 0.0))
        # the learning curve's env steps go on from the checkpoint's (runs saved before session 11 lack the count:
        # their iterations times this run's steps per iteration)
        per_iteration = self.cfg["num_steps_per_env"] * self.env.num_envs
        self.logger.tot_timesteps = int(infos.get("env_steps", (self.current_learning_iteration or 0) * per_iteration))
        self.env.env.set_curriculum_level(float(infos.get("curriculum_level", self.env.env.curriculum.level)))
        self.session_start = time.monotonic()
        return infos

    def progress(self, iterations_done: int, elapsed: float) -> float:
        """The share of the run done: of the wall clock when it has a limit, else of its iterations."""
        return elapsed / self.max_seconds if self.max_seconds else iterations_done / max(self.total_iterations, 1)

    def _anneal(self, progress: float) -> None:
        if self.kl_anneal:
            self.alg.desired_kl = annealed_desired_kl(self.configured_desired_kl, self.kl_anneal, progress)

    def _after_iteration(self, it: int, loss_dict: dict, stats_dict: dict) -> None:
        elapsed, _ = self.clock()
        progress = self.progress(it + 1, elapsed)
        self.env.env.update_curriculum(progress)
        self._anneal(progress)
        for every, fn in self.periodic:
            if every > 0 and it > 0 and it % every == 0:
                fn(self, it)
        if self.max_seconds is not None and elapsed >= self.max_seconds:
            self.save(str(Path(self.logger.log_dir) / f"model_{it}.pt"))
            self.logger.stop_after_log = f"wall-clock limit of {self.max_seconds / 60:.1f} min reached at iteration {it}"

    def iterations_done(self) -> int:
        """Iterations trained so far, a resumed run's from its checkpoint on."""
        return self.current_learning_iteration + 1 if self.current_learning_iteration is not None else 0

    def learn_until_done(self, num_iterations: int) -> str:
        """Train until the iteration count or the wall clock ends it. Every session of a run, a resumed one too,
        starts its robots at random points of their episodes: a resumed run's env is new, and with every robot
        at step 0 its timeouts would come in one wave each episode length (t21's resume: all 512 at once)."""
        self.total_iterations = self.iterations_done() + num_iterations
        self._anneal(self.progress(self.iterations_done(), self.clock()[0]))  # a resumed run's first update too
        try:
            self.learn(num_iterations, init_at_random_ep_len=True)
        except StopTraining as stop:
            return str(stop)
        return f"{num_iterations} iterations done"


def set_torch_threads(threads: int) -> None:
    if threads > 0:
        torch.set_num_threads(threads)

"""The gait prior: a clock-driven swing added to the leg targets while the robot is told to move, and a squat
posture that follows the reference height.

Why: PPO on its own did not discover foot lift-off within the hour (run t4 and the 20-minute probes kept both feet
on the ground, max foot height 2 mm, and so never walked). With the prior each leg flexes hip, knee and ankle
together during its half of the gait clock, which lifts the foot with the sole parallel to the ground:

    s_left  = max(sin(2 pi phase), 0)        s_right = max(-sin(2 pi phase), 0)
    offset  = envelope * amplitude * s * [-1, 0, 0, 2, -1, 0]   (hip pitch, roll, yaw, knee, ankle pitch, roll)

so the policy only has to learn balance and foot placement. The squat posture is one flexion a on both legs (SQUAT_PATTERN),
sized so that the hips drop by the reference's distance below the stand height. Knee 2a and ankle -a tilt shank and
thigh by a each, so with the soles flat the hip-over-ankle height is L cos(a0 + a) + const (fitted to the model's
kinematics: L = 0.632 m, a0 = 0.15 rad, within 0.3 mm for a up to 0.8 rad; tests/test_gait.py checks it); the hip
flexes 0.3 a more, which leans the torso forward by 0.3 a and keeps the CoM over the feet (measured with zero
action: the upright squat to 0.62 m falls backward after 1.6 s, the leaning one after 2.4 s). So

    a(drop) = arccos(cos(a0) - drop / L) - a0,     drop = max(stand height - reference height, 0)

(run t9 never squatted with the height reward alone: 0.768 m for 0.62). ``envelope`` moves at a bounded rate toward
1 while a command flag is set, so stepping starts and stops smoothly. After a stop it falls to 0 (``fade``):

- ``braking``: over the last ``ramp_s`` of the reference's braking, so the prior's last swing has ended when the
  reference comes to rest, where the evaluation starts counting touchdowns as extra ones.
- ``at_rest`` (until session 22): once the shaped reference has come to rest, so the prior swings on for ``ramp_s``
  into the rest. t37 (trained with it) made 81 of its 104 touchdowns at rest in lmo_basic (10 seeds) within 0.4 s
  of the rest beginning, and 8 of its 10 failed runs failed on 3 or more (docs/teacher.md, session 22).

``step_request`` (off by default) lets the policy call for the swing while told to stand, with one more action: a
request above ``REQUEST_THRESHOLD`` drives the envelope toward 1 like a set flag, and one that finds the envelope at
0 restarts the clock so that the swing begins at once, with the left leg for a positive request and the right for a
negative one. Why: PPO did not discover foot lift-off on its own (above), and the seven runs trained under the
protocol's torso push (t15, t49, t54, t67-t70) never learned a quick recovery step at rest (the first one came ~0.5 s
after the push; docs/teacher.md, sessions 40-41); with the request a recovery step is one output away.

``committed_step`` (off by default, with ``step_request``) makes such a request one whole step: the swing it starts
is driven until the named leg's half of the clock is over, and then, unless a flag or a request still holds it, the
envelope drops to 0 there, where both legs' offsets are 0, so the other leg does not begin a swing. Why: t72 kept its
request's exploration noise wide (std 0.47 at the end) and its mean rarely past 0.5 (6 of 16 pushes, envelope <= 0.6):
with held requests a noisy ask is a blip that costs little and a meant one a partial swing; committed, a noisy ask
costs a whole step at rest and a meant one always lands one (docs/teacher.md, session 43).

The prior is a deterministic function of the gait clock and the command stream, like the reference shaping: the
exported controller runs this same code (deploy.LmoController).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twist_lmo.commands import CommandSpec, time_to_rest
from twist_lmo.config import ConfigError

# Per leg, in LEG_JOINTS order (hip pitch, roll, yaw, knee, ankle pitch, roll): the flexion that lifts the foot flat.
SWING_PATTERN = np.array([-1.0, 0.0, 0.0, 2.0, -1.0, 0.0])
# Per leg: the squat flexion, with the hip flexed 0.3 more so the torso leans forward (see above).
SQUAT_PATTERN = np.array([-1.3, 0.0, 0.0, 2.0, -1.0, 0.0])
SQUAT_LEAN = 0.3  # torso pitch per unit of squat flexion, forward (what keeps the soles flat)
_LEFT_RIGHT = np.array([1.0, -1.0])  # the left leg swings while sin(2 pi phase) > 0, the right while it is < 0
FADES = ("braking", "at_rest")  # when the swing fades out after a stop (GaitPrior.fade, see above)
REQUEST_THRESHOLD = 0.5  # |step request action| above which the policy calls for the swing (step_request)


@dataclass(frozen=True)
class GaitPrior:
    amplitude: float  # rad of hip pitch at mid-swing (knee twice that); 0 switches the swing off
    ramp_s: float  # seconds for the envelope to go from 0 to 1 (or back)
    leg_length: float = 0.0  # m, squat posture (see above); 0 switches the posture off
    base_flexion: float = 0.0  # rad, a0 of the default pose
    fade: str = "at_rest"  # FADES: the envelope reaches 0 as the reference comes to rest, or starts falling then
    step_request: bool = False  # one more action: the policy may call for the swing at rest (see above)
    committed_step: bool = False  # a request that starts the swing holds it for the named leg's whole step (see above)

    @classmethod
    def from_cfg(cls, cfg: dict) -> "GaitPrior":
        if "gait_prior" not in cfg["env"]:
            return cls(0.0, 1.0)  # a run saved before the prior existed was trained without one
        c = cfg["env"]["gait_prior"]
        if not isinstance(c, dict):
            raise ConfigError("config key 'env.gait_prior' must be a mapping {amplitude, ramp_s, squat}")
        amp, ramp = c.get("amplitude"), c.get("ramp_s")
        if not isinstance(amp, (int, float)) or not 0.0 <= amp <= 1.0:
            raise ConfigError(f"config key 'env.gait_prior.amplitude' must be a number in [0, 1] rad, got {amp!r}")
        if not isinstance(ramp, (int, float)) or ramp <= 0:
            raise ConfigError(f"config key 'env.gait_prior.ramp_s' must be a number > 0, got {ramp!r}")
        squat = c.get("squat", {"leg_length": 0.0, "base_flexion": 0.0})  # runs saved before the posture had none
        length, a0 = (squat.get(k) if isinstance(squat, dict) else None for k in ("leg_length", "base_flexion"))
        if not isinstance(length, (int, float)) or not (length == 0 or 0.2 <= length <= 2.0):
            raise ConfigError(f"config key 'env.gait_prior.squat.leg_length' must be 0 (off) or in [0.2, 2] m, got {length!r}")
        if not isinstance(a0, (int, float)) or not 0.0 <= a0 < 1.0:
            raise ConfigError(f"config key 'env.gait_prior.squat.base_flexion' must be a number in [0, 1) rad, got {a0!r}")
        fade = c.get("fade", "at_rest")  # runs saved before session 22 faded out once at rest
        if fade not in FADES:
            raise ConfigError(f"config key 'env.gait_prior.fade' must be one of {FADES}, got {fade!r}")
        request = c.get("step_request", False)  # runs saved before session 42 had none
        if not isinstance(request, bool):
            raise ConfigError(f"config key 'env.gait_prior.step_request' must be true or false, got {request!r}")
        if request and amp <= 0:
            raise ConfigError("config key 'env.gait_prior.step_request' needs a swing: env.gait_prior.amplitude is 0")
        committed = c.get("committed_step", False)  # runs saved before session 43 had none
        if not isinstance(committed, bool):
            raise ConfigError(f"config key 'env.gait_prior.committed_step' must be true or false, got {committed!r}")
        if committed and not request:
            raise ConfigError("config key 'env.gait_prior.committed_step' needs env.gait_prior.step_request: true")
        return cls(float(amp), float(ramp), float(length), float(a0), fade, request, committed)

    @classmethod
    def from_dict(cls, d: dict) -> "GaitPrior":
        """From export metadata (``control.gait_prior``; exports before the squat posture have no posture)."""
        fade = d.get("fade", "at_rest")  # exports before format 6 faded out once at rest
        if fade not in FADES:
            raise ValueError(f"control.gait_prior.fade {fade!r} is not one of {list(FADES)}")
        request, committed = d.get("step_request", False), d.get("committed_step", False)  # exports before formats 7, 8 had none
        for key, value in (("step_request", request), ("committed_step", committed)):
            if not isinstance(value, bool):
                raise ValueError(f"control.gait_prior.{key} must be true or false, got {value!r}")
        return cls(float(d["amplitude"]), float(d["ramp_s"]), float(d.get("leg_length", 0.0)), float(d.get("base_flexion", 0.0)),
                   fade, request, committed)

    def to_dict(self) -> dict:
        return {"amplitude": self.amplitude, "ramp_s": self.ramp_s, "leg_length": self.leg_length,
                "base_flexion": self.base_flexion, "fade": self.fade, "step_request": self.step_request,
                "committed_step": self.committed_step, "pattern": SWING_PATTERN.tolist(), "squat_pattern": SQUAT_PATTERN.tolist(),
                "rule": "offset = envelope * amplitude * max(+-sin(2 pi phase), 0) * pattern (left +, right -) "
                        "+ squat_flexion(drop) * squat_pattern; squat_flexion = arccos(cos(base_flexion) - drop / leg_length) "
                        "- base_flexion, drop = max(stand height - reference height, 0); envelope moves at most dt / ramp_s "
                        "per step toward 1 while a command flag is set, else toward 0 (fade at_rest: 1 until the reference "
                        "velocity is at rest) or toward min(1, time_to_rest / ramp_s) (fade braking: time_to_rest = "
                        "max |reference velocity| / max_accel over x, y, yaw). step_request: the action after the legs' is a request; "
                        "above 0.5 in magnitude it drives the envelope toward 1 as a set flag does, and where the envelope "
                        "is 0 it first sets the phase to 0 (positive: left leg first) or 0.5 (negative: right leg first). committed_step: "
                        "a request that sets the phase also drives the envelope toward 1 until the phase leaves the named "
                        "leg's half ([0, 0.5) left, [0.5, 1) right); on that tick, with no flag set and no request above 0.5, "
                        "the envelope is 0"}

    @property
    def active(self) -> bool:
        return self.amplitude > 0 or self.leg_length > 0

    def squat_flexion(self, drop: np.ndarray) -> np.ndarray:
        """(N,) flexion a that lowers the pelvis by ``drop`` (N,) metres (0 for no drop or no posture)."""
        if self.leg_length <= 0:
            return np.zeros_like(drop)
        c = np.cos(self.base_flexion) - np.maximum(drop, 0.0) / self.leg_length
        return np.arccos(np.maximum(c, -1.0)) - self.base_flexion

    def envelope(self, envelope: np.ndarray, u: np.ndarray, reference: np.ndarray, spec: CommandSpec,
                 request: np.ndarray | None = None, stepping: np.ndarray | None = None,
                 step_over: np.ndarray | None = None) -> np.ndarray:
        """One control step of the envelopes (N,) toward their drive for commands u (N,4), shaped references (N,4)
        and the policy's step requests (N,) if any, at most dt / ramp_s per step (module docstring: ``fade``); with
        ``committed_step``, the robots' committed steps (``stepping``, from ``start_steps``) drive it too, and where
        one is over with nothing else driving (``step_over``) it is 0."""
        if self.fade == "at_rest":
            drive = is_moving(u, reference).astype(float)
        else:
            drive = np.where(flag_set(u), 1.0, np.minimum(time_to_rest(reference, spec) / self.ramp_s, 1.0))
        if request is not None:
            drive = np.maximum(drive, np.abs(request) > REQUEST_THRESHOLD)
        if stepping is not None:
            drive = np.maximum(drive, stepping != 0)
        step = spec.dt / self.ramp_s
        moved = envelope + np.minimum(np.maximum(drive - envelope, -step), step)  # stays in [0, 1]
        return moved if step_over is None else np.where(step_over & (drive <= 0), 0.0, moved)

    def start_steps(self, phase: np.ndarray, envelope: np.ndarray, stepping: np.ndarray,
                    request: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The gait phases (N,) after the policy's step requests (N,): a request that finds the swing off (envelope 0)
        restarts the clock where the leg it names begins its swing (left: 0, right: 0.5); others leave it running.
        With ``committed_step`` also the robots' committed steps (N,: +1 left, -1 right, 0 none), a request's from
        its restart until the phase leaves the named leg's half, and where one ended on this tick (N, bool)."""
        onset = (envelope <= 1e-9) & (np.abs(request) > REQUEST_THRESHOLD)
        phase = np.where(onset, np.where(request > 0, 0.0, 0.5), phase)
        if not self.committed_step:
            return phase, stepping, np.zeros(len(phase), bool)
        right_half = np.mod(phase + 1e-6, 1.0) >= 0.5  # (the clock sums dt / period: 0.5 and 1 may come out a hair short)
        over = ((stepping > 0) & right_half) | ((stepping < 0) & ~right_half)
        stepping = np.where(onset, np.sign(request), np.where(over, 0.0, stepping))
        return phase, stepping, over & ~onset

    def advance(self, phase: np.ndarray, envelope: np.ndarray, stepping: np.ndarray, u: np.ndarray, reference: np.ndarray,
                spec: CommandSpec, request: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One control step of the prior's state: phases, envelopes and committed steps (each (N,)) under commands u
        (N,4), shaped references (N,4) and the policy's step requests (N,) if any; the clock restarts (``start_steps``)
        before the envelope moves. The env and deploy.LmoController both step the prior with this."""
        step_over = None
        if request is not None:
            phase, stepping, step_over = self.start_steps(phase, envelope, stepping, request)
        return phase, self.envelope(envelope, u, reference, spec, request, stepping, step_over), stepping

    def leg_offsets(self, phase: np.ndarray, envelope: np.ndarray, drop: np.ndarray | None = None) -> np.ndarray:
        """(N, 12) leg target offsets, LEG_JOINTS order, for gait phases (N,), envelopes (N,) and squat drops (N,),
        the reference height's distance below the stand height."""
        swing = np.maximum(np.sin(2 * np.pi * phase)[:, None] * _LEFT_RIGHT, 0.0)  # (N, 2): left, right
        gain = (self.amplitude * envelope)[:, None] * swing
        offsets = gain[:, :, None] * SWING_PATTERN[None, None, :]
        if drop is not None and self.leg_length > 0:
            offsets = offsets + self.squat_flexion(drop)[:, None, None] * SQUAT_PATTERN[None, None, :]
        return offsets.reshape(len(phase), 2 * len(SWING_PATTERN))


def flag_set(u: np.ndarray) -> np.ndarray:
    """A command's s_x, s_y or s_psi flag is set: (N,) bool for commands u (N,4)."""
    return np.abs(u[:, :3]).max(axis=1) > 0


def reference_at_rest(reference: np.ndarray) -> np.ndarray:
    """The shaped reference velocity has come to rest (a squat's height may still move): (N,) bool."""
    return np.abs(reference[:, :3]).max(axis=1) <= 1e-6


def is_moving(u: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """A command flag is set, or the shaped reference velocity has not yet come to rest: (N,) bool."""
    return flag_set(u) | ~reference_at_rest(reference)

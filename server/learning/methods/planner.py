"""Skoglund, Iliev & Palm's next-state planner (NSP), in joint space.

    q̈ = α(−q̇ + β(q_g − q) + γ(t)(q_d(t) − q))

drives the arm from where it is along the demonstration q_d (the template re-targeted by the
transform model to this start and the goal), the tracking gain γ set per joint and step from the
spread of the demonstrated paths (re-targeted to common endpoints, as the paper's hand states are
relative to the object): tight where the demos agree (near the grasp), loose where they differ.
The goal posture q_g comes from the shared observation → final-posture regressor.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Annotated

import numpy as np
from pydantic import ConfigDict, Field
from pydantic.dataclasses import dataclass as settings_dataclass

from server.learning.generators import JOINTS
from server.learning.methods import final_posture
from server.learning.methods.base import FitContext, Method, as_array, fit_in_one_pass, register, subsample
from server.learning.methods.final_posture import FinalPostureRegressor
from server.learning.template import resample
from server.learning.transform import transform_to_endpoints

SPREAD_ROWS = 2000  # trajectories the demonstrations' spread is measured on


@settings_dataclass(frozen=True, config=ConfigDict(extra="forbid", strict=True))
class NSPConfig:
    """The next-state planner's settings (the paper's): a job's ``method_settings.nsp`` overrides these."""

    alpha: Annotated[float, Field(gt=0.0, le=1000.0, description="α, the velocity gain (paper: 8).")] = 8.0
    beta: Annotated[float, Field(ge=0.0, le=1000.0, description="β, the pull to the goal (paper: 0).")] = 0.0
    gamma_scale: Annotated[
        float, Field(ge=0.0, le=100.0, description="γ = this / √Var, the pull to the demonstration (paper: 0.3).")
    ] = 0.3
    dt: Annotated[float, Field(gt=0.0, le=1.0, description="The integration step, s (paper: 0.01).")] = 0.01
    # Our choice: the paper runs the planner until the hand is at the target; we run it, after the
    # demonstration's end, until the slowest joint's remaining lag has decayed to this fraction.
    settle_fraction: Annotated[
        float, Field(gt=0.0, le=1.0, description="Run on until the lag has decayed to this fraction.")
    ] = 0.001


def tracking_gains(spread: np.ndarray, config: NSPConfig) -> np.ndarray:
    """``(S,5)`` γ from the demos' per-step standard deviation ``(S,5)``, capped at α/4 so that the
    planner stays critically damped or slower (the paper's stability condition α ≥ 4γ)."""
    return np.minimum(config.gamma_scale / np.maximum(spread, 1e-6), config.alpha / 4)


def settle_time(gains: np.ndarray, config: NSPConfig) -> float:
    """Seconds after the demonstration's end for the planner to close all but ``settle_fraction``
    of the lag, from the slowest pole of its dynamics at the final gains ``(5,)``."""
    discriminant = np.maximum(config.alpha**2 / 4 - config.alpha * gains, 0.0)
    slowest = float(np.min(config.alpha / 2 - np.sqrt(discriminant)))
    # 1.5×: margin for the (1 + pt) factor of a critically damped double pole
    return 1.5 * np.log(1 / config.settle_fraction) / slowest


def plan(desired: np.ndarray, goal: np.ndarray, gains: np.ndarray, duration_s: float, config: NSPConfig) -> np.ndarray:
    """Integrate the NSP from rest at ``desired[:, 0]``.

    desired: ``(N,S,5)`` demonstrations for each case, played over ``duration_s`` then held at
    their end; goal ``(N,5)``; gains: ``(S,5)``. Returns the paths ``(N,S,5)`` over ``duration_s``
    plus the settling time, sampled evenly in time.
    """
    steps = desired.shape[1]
    demo_ticks = max(1, int(round(duration_s / config.dt)))
    ticks = demo_ticks + int(round(settle_time(gains[-1], config) / config.dt))
    q, velocity = desired[:, 0].copy(), np.zeros_like(goal)
    path = [q.copy()]
    for tick in range(1, ticks + 1):
        phase = min(tick / demo_ticks, 1.0) * (steps - 1)
        low = min(int(phase), steps - 2)
        frac = phase - low
        target = desired[:, low] * (1 - frac) + desired[:, low + 1] * frac
        gain = gains[low] * (1 - frac) + gains[low + 1] * frac
        velocity = velocity + config.dt * config.alpha * (-velocity + config.beta * (goal - q) + gain * (target - q))
        q = q + config.dt * velocity
        path.append(q.copy())
    return np.stack([resample(p, steps) for p in np.stack(path, axis=1)])


@dataclass
class NextStatePlanner:
    config: NSPConfig
    template: np.ndarray  # (S,5) the demonstrations' average
    gains: np.ndarray  # (S,5) γ
    duration_s: float
    goals: FinalPostureRegressor
    kind: str = "nsp"

    @property
    def play_duration_s(self) -> float:
        """The planned motion lasts the demonstration plus the settling time."""
        return self.duration_s + settle_time(self.gains[-1], self.config)

    def generate(self, inputs: np.ndarray) -> np.ndarray:
        inputs = np.atleast_2d(np.asarray(inputs, float))
        starts, goal = inputs[:, -JOINTS:], self.goals.predict(inputs[:, :-JOINTS])
        desired = transform_to_endpoints(self.template, starts, goal).reshape(len(inputs), -1, JOINTS)
        return plan(desired, goal, self.gains, self.duration_s, self.config)

    def state(self) -> dict:
        return {
            "config": asdict(self.config),
            "template": self.template,
            "gains": self.gains,
            "duration_s": self.duration_s,
            "goals": self.goals.state(),
        }

    @classmethod
    def from_state(cls, state: dict) -> NextStatePlanner:
        return cls(
            NSPConfig(**state["config"]),
            as_array(state["template"]),
            as_array(state["gains"]),
            float(state["duration_s"]),
            FinalPostureRegressor.from_state(state["goals"]),
        )


def shape_spread(trajectories: np.ndarray, template: np.ndarray) -> np.ndarray:
    """``(S,5)`` per-step standard deviation of the trajectories ``(N,S,5)`` once each is re-targeted
    to the template's endpoints: how much the demonstrated paths disagree, as the paper's
    object-relative hand states do, without the spread of the grasps themselves."""
    aligned = np.stack([transform_to_endpoints(t, template[0], template[-1]) for t in trajectories])
    return aligned.std(axis=0)


def build(inputs: np.ndarray, trajectories: np.ndarray, context: FitContext, config: NSPConfig | None = None):
    config = config or NSPConfig(**context.settings)
    template = context.template.mean.astype(float)
    rows = subsample(len(trajectories), SPREAD_ROWS, context.config.seed)
    return NextStatePlanner(
        config,
        template,
        tracking_gains(shape_spread(trajectories[rows].astype(float), template), config),
        context.template.duration_s,
        FinalPostureRegressor.fit(inputs, trajectories),
    )


register(
    Method(
        "nsp",
        "next-state planner: VITE-like dynamics tracking the re-targeted demonstration, gains from its variance",
        "Skoglund, Iliev & Palm, §1.3.3",
        lambda inputs, trajectories, context: fit_in_one_pass(build, inputs, trajectories, context),
        NextStatePlanner.from_state,
        goal_from=final_posture.NAME,
        settings=NSPConfig,
    )
)

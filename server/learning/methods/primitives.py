"""Movement-primitive baselines from ``movement-primitives``: a ProMP conditioned on the start and
the final posture, and a DMP configured with them. The final posture for a new observation comes
from the shared observation → final-posture regressor."""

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

WEIGHTS_PER_JOINT = 10  # the library's default basis size


@settings_dataclass(frozen=True, config=ConfigDict(extra="forbid", strict=True))
class ProMPConfig:
    """ProMP's settings: a job's ``method_settings.promp`` overrides these."""

    weights_per_joint: Annotated[int, Field(ge=2, le=200, description="Basis functions per joint.")] = WEIGHTS_PER_JOINT
    max_rows: Annotated[
        int, Field(ge=10, le=100000, description="Trajectories the weight distribution is fitted on.")
    ] = 600
    via_point_variance: Annotated[
        float, Field(gt=0.0, le=1.0, description="How hard the start and end are pinned, rad².")
    ] = 1e-06


@dataclass
class ConditionedProMP:
    config: ProMPConfig
    weight_mean: np.ndarray  # (5·W,)
    weight_cov: np.ndarray  # (5·W, 5·W)
    steps: int
    goals: FinalPostureRegressor
    kind: str = "promp"

    def __post_init__(self) -> None:
        from movement_primitives.promp import ProMP  # on use: an API process lists methods without it

        self.promp = ProMP(JOINTS, self.config.weights_per_joint)
        self.promp.from_weight_distribution(self.weight_mean, self.weight_cov)

    def generate(self, inputs: np.ndarray) -> np.ndarray:
        inputs = np.atleast_2d(np.asarray(inputs, float))
        goals = self.goals.predict(inputs[:, :-JOINTS])
        pinned = self.config.via_point_variance * np.eye(JOINTS)
        times = np.linspace(0.0, 1.0, self.steps)
        out = np.empty((len(inputs), self.steps, JOINTS))
        for i, (start, goal) in enumerate(zip(inputs[:, -JOINTS:], goals, strict=True)):
            conditioned = self.promp.condition_position(start, pinned, t=0.0).condition_position(goal, pinned, t=1.0)
            out[i] = conditioned.mean_trajectory(times)
        return out

    def state(self) -> dict:
        return {
            "config": asdict(self.config),
            "weight_mean": self.weight_mean,
            "weight_cov": self.weight_cov,
            "steps": self.steps,
            "goals": self.goals.state(),
        }

    @classmethod
    def from_state(cls, state: dict) -> ConditionedProMP:
        return cls(
            ProMPConfig(**state["config"]),
            as_array(state["weight_mean"]),
            as_array(state["weight_cov"]),
            int(state["steps"]),
            FinalPostureRegressor.from_state(state["goals"]),
        )


def build_promp(inputs: np.ndarray, trajectories: np.ndarray, context: FitContext, config: ProMPConfig | None = None):
    from movement_primitives.promp import ProMP  # on use: an API process lists methods without it

    config = config or ProMPConfig(**context.settings)
    rows = subsample(len(inputs), config.max_rows, context.config.seed)
    steps = trajectories.shape[1]
    promp = ProMP(JOINTS, config.weights_per_joint)
    promp.imitate(np.tile(np.linspace(0.0, 1.0, steps), (len(rows), 1)), trajectories[rows].astype(float))
    return ConditionedProMP(
        config, promp.weight_mean, promp.weight_cov, steps, FinalPostureRegressor.fit(inputs, trajectories)
    )


@settings_dataclass(frozen=True, config=ConfigDict(extra="forbid", strict=True))
class DMPConfig:
    """The DMP's settings: a job's ``method_settings.dmp`` overrides these."""

    weights_per_joint: Annotated[int, Field(ge=2, le=200, description="Basis functions per joint.")] = WEIGHTS_PER_JOINT
    integration_steps: Annotated[
        int, Field(ge=2, le=100000, description="Steps of the rollout over the template's duration.")
    ] = 100


@dataclass
class GoalDMP:
    config: DMPConfig
    template: np.ndarray  # (S,5) the demonstrations' average, imitated once
    duration_s: float
    goals: FinalPostureRegressor
    kind: str = "dmp"

    def __post_init__(self) -> None:
        from movement_primitives.dmp import DMP  # on use: an API process lists methods without it

        dt = self.duration_s / self.config.integration_steps
        dmp = DMP(JOINTS, execution_time=self.duration_s, dt=dt, n_weights_per_dim=self.config.weights_per_joint)
        dmp.imitate(np.linspace(0.0, self.duration_s, len(self.template)), self.template)
        steps = len(self.template)

        def rollout(start: float, goal: float) -> np.ndarray:
            dmp.configure(start_y=np.full(JOINTS, start), goal_y=np.full(JOINTS, goal))
            return resample(dmp.open_loop()[1], steps)

        # A DMP's transformation system is linear in its state, driven by the goal, the start
        # (through the forcing term's scaling) and a forcing term that depends on the phase alone:
        # each joint's rollout is affine in its start and goal, and so is the resampling. Three
        # rollouts give it for every start and goal (one per row took a configuration's
        # evaluation 30 s: the library integrates in Python, at 1 ms steps).
        self.offset = rollout(0.0, 0.0)  # (S,5)
        self.per_start = rollout(1.0, 0.0) - self.offset  # (S,5): the path's change per radian of start
        self.per_goal = rollout(0.0, 1.0) - self.offset  # (S,5): and per radian of goal

    def generate(self, inputs: np.ndarray) -> np.ndarray:
        """``(N,F+5)`` → ``(N,S,5)``: each row's DMP from its start (J₀) to its predicted final posture."""
        inputs = np.atleast_2d(np.asarray(inputs, float))
        goals = self.goals.predict(inputs[:, :-JOINTS])  # (N,5)
        starts = inputs[:, -JOINTS:]  # (N,5)
        return self.offset + starts[:, None] * self.per_start + goals[:, None] * self.per_goal

    def state(self) -> dict:
        return {
            "config": asdict(self.config),
            "template": self.template,
            "duration_s": self.duration_s,
            "goals": self.goals.state(),
        }

    @classmethod
    def from_state(cls, state: dict) -> GoalDMP:
        return cls(
            DMPConfig(**state["config"]),
            as_array(state["template"]),
            float(state["duration_s"]),
            FinalPostureRegressor.from_state(state["goals"]),
        )


def build_dmp(inputs: np.ndarray, trajectories: np.ndarray, context: FitContext, config: DMPConfig | None = None):
    config = config or DMPConfig(**context.settings)
    template = context.template
    return GoalDMP(
        config, template.mean.astype(float), template.duration_s, FinalPostureRegressor.fit(inputs, trajectories)
    )


register(
    Method(
        "promp",
        "probabilistic movement primitive conditioned on the start and the regressed final posture",
        "movement-primitives (Paraschos et al. 2013)",
        lambda inputs, trajectories, context: fit_in_one_pass(build_promp, inputs, trajectories, context),
        ConditionedProMP.from_state,
        goal_from=final_posture.NAME,
        settings=ProMPConfig,
    )
)
register(
    Method(
        "dmp",
        "dynamic movement primitive of the template, configured with the start and the regressed final posture",
        "movement-primitives (Ijspeert et al. 2013)",
        lambda inputs, trajectories, context: fit_in_one_pass(build_dmp, inputs, trajectories, context),
        GoalDMP.from_state,
        goal_from=final_posture.NAME,
        settings=DMPConfig,
    )
)

"""Lin et al.'s skill model: a Gaussian mixture over (time, inputs, joints) fitted by EM from a
k-means++ start, and Gaussian mixture regression to reproduce (the ``gmr`` library).

Conditioning on the observation features and the start posture as well as on time lets one
model generalise over targets and starts. The demonstrations reach it synchronised: the template
and the transform model put every row on the same time base, which is what DTW does in the paper.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Annotated

import numpy as np
from pydantic import ConfigDict, Field
from pydantic.dataclasses import dataclass as settings_dataclass

from server.learning.generators import JOINTS
from server.learning.methods.base import FitContext, Method, as_array, fit_in_one_pass, register, subsample


@settings_dataclass(frozen=True, config=ConfigDict(extra="forbid", strict=True))
class GMRConfig:
    """GMR's settings: a job's ``method_settings.gmr`` overrides these."""

    # Our choice: about two per taught grasp (the paper does not say).
    components: Annotated[int, Field(ge=1, le=500, description="Gaussian components.")] = 24
    max_rows: Annotated[int, Field(ge=10, le=100000, description="Trajectories EM fits (× steps points).")] = 480
    em_iterations: Annotated[int, Field(ge=1, le=10000, description="EM iterations at most.")] = 100


@dataclass
class MixtureRegression:
    config: GMRConfig
    priors: np.ndarray  # (K,)
    means: np.ndarray  # (K,D) D = 1 + F + 5 + 5
    covariances: np.ndarray  # (K,D,D)
    mean: np.ndarray  # (D,) standardisation of the joint space
    std: np.ndarray
    steps: int
    kind: str = "gmr"

    def __post_init__(self) -> None:
        from gmr import GMM  # on use: an API process lists methods without it

        self.gmm = GMM(len(self.priors), self.priors, self.means, self.covariances)

    def generate(self, inputs: np.ndarray) -> np.ndarray:
        inputs = np.atleast_2d(np.asarray(inputs, float))
        given = _with_time(inputs, self.steps)
        d_in = given.shape[1]
        normalised = (given - self.mean[:d_in]) / self.std[:d_in]
        joints = self.gmm.predict(np.arange(d_in), normalised)
        joints = joints * self.std[d_in:] + self.mean[d_in:]
        return joints.reshape(len(inputs), self.steps, JOINTS)

    def state(self) -> dict:
        return {
            "config": asdict(self.config),
            **{k: getattr(self, k) for k in ("priors", "means", "covariances", "mean", "std")},
            "steps": self.steps,
        }

    @classmethod
    def from_state(cls, state: dict) -> MixtureRegression:
        priors, means, covariances, mean, std = (
            as_array(state[k]).astype(float) for k in ("priors", "means", "covariances", "mean", "std")
        )
        return cls(GMRConfig(**state["config"]), priors, means, covariances, mean, std, int(state["steps"]))


def _with_time(inputs: np.ndarray, steps: int) -> np.ndarray:
    """Inputs ``(N,F+5)`` → ``(N·S, 1+F+5)`` rows (t in 0..1, inputs), step-major within a row."""
    t = np.tile(np.linspace(0.0, 1.0, steps), len(inputs))[:, None]
    return np.concatenate([t, np.repeat(inputs, steps, axis=0)], axis=1)


def build(inputs: np.ndarray, trajectories: np.ndarray, context: FitContext, config: GMRConfig | None = None):
    from gmr import GMM  # on use: an API process lists methods without it

    config = config or GMRConfig(**context.settings)
    rows = subsample(len(inputs), config.max_rows, context.config.seed)
    steps = trajectories.shape[1]
    samples = np.concatenate(
        [_with_time(inputs[rows].astype(float), steps), trajectories[rows].reshape(-1, JOINTS).astype(float)], axis=1
    )
    mean, std = samples.mean(axis=0), np.maximum(samples.std(axis=0), 1e-6)
    gmm = GMM(config.components, random_state=context.config.seed).from_samples(
        (samples - mean) / std, n_iter=config.em_iterations, init_params="kmeans++"
    )
    return MixtureRegression(config, gmm.priors, gmm.means, gmm.covariances, mean, std, steps)


register(
    Method(
        "gmr",
        "Gaussian mixture over (time, inputs, joints) by EM, reproduced by Gaussian mixture regression",
        "Lin et al. 2017, §III-C",
        lambda inputs, trajectories, context: fit_in_one_pass(build, inputs, trajectories, context),
        MixtureRegression.from_state,
        settings=GMRConfig,
    )
)

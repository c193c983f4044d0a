"""A diffusion policy (after Chi et al., "Diffusion Policy", RSS 2023), on this problem's terms.

The whole trajectory ``(S,5)`` is one sample to denoise, conditioned on the observation features
and J₀ (the generator's inputs). An MLP predicts the clean trajectory from a noisy, normalised,
flattened one, the conditioning and the diffusion step's sinusoidal embedding. Diffusion Policy
predicts the noise instead; here that trained to a validation error above the data's own spread
within the preset's epochs (12 epochs of 30,000 rows: normalised MSE 2.0, against 0.001 for the
clean-trajectory target): DDIM's first steps turn predicted noise into a clean estimate by
dividing by √ᾱ, 0.14 at the first of its 10 steps, so the noise's error is magnified sevenfold
where the sampler starts. The noise schedule (squared-cosine, as Diffusion Policy uses) and both
samplers come from ``diffusers``:
DDPM's forward process noises the training samples, DDIM's deterministic sampler (η = 0) denoises
in a few steps at inference. Every row starts from the same seeded noise, so a trajectory depends
on its inputs only: predict, the metrics and the bench map see the same one. The network is in
``networks/diffusion.py``.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import ConfigDict, Field
from pydantic.dataclasses import dataclass

from server.learning.methods.base import Method, network_module_functions, register


@dataclass(frozen=True, config=ConfigDict(extra="forbid", strict=True))
class DiffusionConfig:
    """The diffusion policy's settings: a job's ``method_settings.diffusion`` overrides these."""

    hidden: Annotated[int, Field(ge=8, le=4096, description="The denoiser's width.")] = 256
    layers: Annotated[int, Field(ge=1, le=16, description="Hidden layers.")] = 3
    time_embedding: Annotated[int, Field(ge=2, le=512, description="The diffusion step's embedding size (even).")] = 32
    train_timesteps: Annotated[int, Field(ge=2, le=10_000, description="DDPM steps (Diffusion Policy: 100).")] = 100
    inference_steps: Annotated[int, Field(ge=1, le=1000, description="DDIM steps at inference (DP: 10-16).")] = 10
    noise_seed: Annotated[int, Field(ge=0, le=2**32 - 1, description="The starting noise every row shares.")] = 0
    clip_range: Annotated[float, Field(gt=0.0, le=100.0, description="Clip to ± this many spreads.")] = 4.0
    prediction: Annotated[
        Literal["sample", "epsilon"], Field(description="What the denoiser predicts: sample or epsilon (noise).")
    ] = "sample"

    def __post_init__(self) -> None:
        if self.time_embedding % 2:
            raise ValueError(f"time_embedding {self.time_embedding} is not even")
        if self.inference_steps > self.train_timesteps:
            raise ValueError(f"inference_steps {self.inference_steps} exceed train_timesteps {self.train_timesteps}")


register(
    Method(
        "diffusion",
        "diffusion policy: DDPM-trained MLP denoiser of the whole trajectory, DDIM sampling (10 steps)",
        "Chi et al. 2023 (Diffusion Policy); schedules from diffusers",
        *network_module_functions("server.learning.networks.diffusion"),
        settings=DiffusionConfig,
    )
)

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
on its inputs only: predict, the metrics and the bench map see the same one.
"""

from __future__ import annotations

from typing import Annotated, Literal

import torch
from pydantic import ConfigDict, Field
from pydantic.dataclasses import dataclass
from torch import nn

from server.learning.generators import JOINTS
from server.learning.methods.base import FitContext, Method, register
from server.learning.methods.network import NetworkPolicy, fit_policy, policy_from_state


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


def _schedulers(config: DiffusionConfig):
    from diffusers import DDIMScheduler, DDPMScheduler  # imported on use: it takes seconds

    settings = {
        "num_train_timesteps": config.train_timesteps,
        "beta_schedule": "squaredcos_cap_v2",
        "clip_sample": True,
        "clip_sample_range": config.clip_range,
        "prediction_type": config.prediction,
    }
    return DDPMScheduler(**settings), DDIMScheduler(**settings)


class Denoiser(nn.Module):
    """Denoises normalised trajectories, with the schedules that train and sample it."""

    def __init__(self, config: DiffusionConfig, input_size: int, steps: int) -> None:
        super().__init__()
        self.config, self.steps = config, steps
        size = steps * JOINTS
        layers: list[nn.Module] = [nn.Linear(size + input_size + config.time_embedding, config.hidden), nn.Mish()]
        for _ in range(config.layers - 1):
            layers += [nn.Linear(config.hidden, config.hidden), nn.Mish()]
        layers.append(nn.Linear(config.hidden, size))
        self.net = nn.Sequential(*layers)
        self.noising, self.sampler = _schedulers(config)

    def forward(self, noisy: torch.Tensor, timesteps: torch.Tensor, inputs: torch.Tensor) -> torch.Tensor:
        """Noisy ``(B,S·5)`` at steps ``(B,)`` given inputs ``(B,F)`` → the prediction ``(B,S·5)``
        (the clean trajectory or the noise, as ``config.prediction`` says)."""
        from diffusers.models.embeddings import get_timestep_embedding

        embedding = get_timestep_embedding(timesteps, self.config.time_embedding).to(noisy.dtype)
        return self.net(torch.cat([noisy, inputs, embedding], dim=1))

    def training_loss(self, inputs: torch.Tensor, trajectories: torch.Tensor) -> torch.Tensor:
        clean = trajectories.flatten(1)
        noise = torch.randn_like(clean)
        timesteps = torch.randint(0, self.config.train_timesteps, (len(clean),), device=clean.device)
        noisy = self.noising.add_noise(clean, noise, timesteps)
        return nn.functional.mse_loss(
            self(noisy, timesteps, inputs), noise if self.config.prediction == "epsilon" else clean
        )

    def infer(self, inputs: torch.Tensor) -> torch.Tensor:
        start = torch.randn(self.steps * JOINTS, generator=torch.Generator().manual_seed(self.config.noise_seed))
        sample = start.to(inputs.device).expand(len(inputs), -1).clone()
        self.sampler.set_timesteps(self.config.inference_steps, device=inputs.device)
        for timestep in self.sampler.timesteps:
            noise = self(sample, timestep.expand(len(inputs)), inputs)
            sample = self.sampler.step(noise, timestep, sample, eta=0.0).prev_sample
        return sample.reshape(len(inputs), self.steps, JOINTS)


def _build(config: DiffusionConfig, input_size: int, steps: int) -> nn.Module:
    return Denoiser(config, input_size, steps)


def _fit(inputs, trajectories, context: FitContext) -> tuple[NetworkPolicy, list]:
    return fit_policy("diffusion", DiffusionConfig(**context.settings), _build, inputs, trajectories, context)


register(
    Method(
        "diffusion",
        "diffusion policy: DDPM-trained MLP denoiser of the whole trajectory, DDIM sampling (10 steps)",
        "Chi et al. 2023 (Diffusion Policy); schedules from diffusers",
        _fit,
        lambda state: policy_from_state("diffusion", state, DiffusionConfig, _build),
        settings=DiffusionConfig,
    )
)

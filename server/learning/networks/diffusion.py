"""The diffusion policy's network and schedules (``methods/diffusion.py`` registers the method and
holds its settings)."""

from __future__ import annotations

import torch
from torch import nn

from server.learning.generators import JOINTS
from server.learning.methods.base import FitContext
from server.learning.methods.diffusion import DiffusionConfig
from server.learning.networks.policy import NetworkPolicy, fit_policy, policy_from_state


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


def build(config: DiffusionConfig, input_size: int, steps: int) -> nn.Module:
    return Denoiser(config, input_size, steps)


def fit(inputs, trajectories, context: FitContext) -> tuple[NetworkPolicy, list]:
    return fit_policy("diffusion", DiffusionConfig(**context.settings), build, inputs, trajectories, context)


def load(state: dict) -> NetworkPolicy:
    return policy_from_state("diffusion", state, DiffusionConfig, build)

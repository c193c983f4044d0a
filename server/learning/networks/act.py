"""The ACT policy's network (``methods/act.py`` registers the method and holds its settings)."""

from __future__ import annotations

import torch
from torch import nn

from server.learning.generators import JOINTS
from server.learning.methods.act import ACTConfig
from server.learning.methods.base import FitContext
from server.learning.networks.policy import NetworkPolicy, fit_policy, policy_from_state


class ActionChunker(nn.Module):
    def __init__(self, config: ACTConfig, input_size: int, steps: int) -> None:
        super().__init__()
        self.config, self.steps = config, steps
        width = config.width
        self.condition = nn.Linear(input_size, width)
        self.from_latent = nn.Linear(config.latent, width)
        self.memory_position = nn.Parameter(torch.randn(2, width) * 0.02)  # conditioning, z
        self.queries = nn.Parameter(torch.randn(steps, width) * 0.02)  # one per step of the chunk

        def layer(kind):
            return kind(width, config.heads, config.feedforward, config.dropout, batch_first=True)

        self.decoder = nn.TransformerDecoder(layer(nn.TransformerDecoderLayer), config.layers)
        self.head = nn.Linear(width, JOINTS)
        # The CVAE encoder: [CLS, conditioning, the chunk's steps] → z's mean and log-variance.
        self.cls = nn.Parameter(torch.randn(1, width) * 0.02)
        self.from_step = nn.Linear(JOINTS, width)
        self.encoder_position = nn.Parameter(torch.randn(steps + 2, width) * 0.02)
        self.encoder = nn.TransformerEncoder(
            layer(nn.TransformerEncoderLayer), config.layers, enable_nested_tensor=False
        )
        self.to_latent = nn.Linear(width, 2 * config.latent)

    def decode(self, inputs: torch.Tensor, latent: torch.Tensor) -> torch.Tensor:
        """Inputs ``(B,F)`` and z ``(B,L)`` → the chunk ``(B,S,5)``."""
        memory = torch.stack([self.condition(inputs), self.from_latent(latent)], dim=1) + self.memory_position
        hidden = self.decoder(self.queries.expand(len(inputs), -1, -1), memory)
        return self.head(hidden)

    def training_loss(self, inputs: torch.Tensor, trajectories: torch.Tensor) -> torch.Tensor:
        batch = len(inputs)
        tokens = torch.cat(
            [self.cls.expand(batch, -1, -1), self.condition(inputs)[:, None], self.from_step(trajectories)], dim=1
        )
        mean, log_variance = self.to_latent(self.encoder(tokens + self.encoder_position)[:, 0]).chunk(2, dim=1)
        latent = mean + torch.randn_like(mean) * torch.exp(0.5 * log_variance)
        reconstruction = nn.functional.l1_loss(self.decode(inputs, latent), trajectories)
        kl = -0.5 * torch.mean(torch.sum(1 + log_variance - mean**2 - log_variance.exp(), dim=1))
        return reconstruction + self.config.kl_weight * kl

    def infer(self, inputs: torch.Tensor) -> torch.Tensor:
        return self.decode(inputs, torch.zeros(len(inputs), self.config.latent, device=inputs.device))


def build(config: ACTConfig, input_size: int, steps: int) -> nn.Module:
    return ActionChunker(config, input_size, steps)


def fit(inputs, trajectories, context: FitContext) -> tuple[NetworkPolicy, list]:
    return fit_policy("act", ACTConfig(**context.settings), build, inputs, trajectories, context)


def load(state: dict) -> NetworkPolicy:
    return policy_from_state("act", state, ACTConfig, build)

"""An ACT-style policy (after Zhao et al., "Action Chunking with Transformers", RSS 2023).

The chunk is the whole trajectory: a transformer decoder turns one learned query per step into
that step's five joints, attending to the conditioning (the observation features and J₀, as one
token) and a style latent z. As in ACT, z comes from a CVAE encoder that reads the true chunk
while training (L1 reconstruction plus a KL term weighted by β) and is zero at inference, so the
same inputs always give the same trajectory. The observation here is four numbers, not camera
images: there is no image backbone, and the conditioning is one token instead of a feature map.
"""

from __future__ import annotations

from typing import Annotated

import torch
from pydantic import ConfigDict, Field
from pydantic.dataclasses import dataclass
from torch import nn

from server.learning.generators import JOINTS
from server.learning.methods.base import FitContext, Method, register
from server.learning.methods.network import NetworkPolicy, fit_policy, policy_from_state


@dataclass(frozen=True, config=ConfigDict(extra="forbid", strict=True))
class ACTConfig:
    """ACT's settings: a job's ``method_settings.act`` overrides these."""

    width: Annotated[int, Field(ge=8, le=1024, description="The model dimension (ACT: 512, for images).")] = 64
    heads: Annotated[int, Field(ge=1, le=32, description="Attention heads; they divide the width.")] = 4
    layers: Annotated[int, Field(ge=1, le=12, description="Decoder and CVAE encoder layers (ACT: 7, 4).")] = 1
    feedforward: Annotated[int, Field(ge=8, le=8192, description="Feed-forward width (ACT: 3200).")] = 128
    latent: Annotated[int, Field(ge=1, le=256, description="The style variable z's size (ACT: 32).")] = 16
    kl_weight: Annotated[float, Field(ge=0.0, le=1000.0, description="β on the KL term (ACT's: 10).")] = 10.0
    dropout: Annotated[float, Field(ge=0.0, le=0.9, description="Dropout (ACT's: 0.1).")] = 0.1

    def __post_init__(self) -> None:
        if self.width % self.heads:
            raise ValueError(f"width {self.width} is not a multiple of heads {self.heads}")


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


def _build(config: ACTConfig, input_size: int, steps: int) -> nn.Module:
    return ActionChunker(config, input_size, steps)


def _fit(inputs, trajectories, context: FitContext) -> tuple[NetworkPolicy, list]:
    return fit_policy("act", ACTConfig(**context.settings), _build, inputs, trajectories, context)


register(
    Method(
        "act",
        "ACT-style transformer: the whole trajectory as one action chunk, CVAE style latent (zero at inference)",
        "Zhao et al. 2023 (ACT)",
        _fit,
        lambda state: policy_from_state("act", state, ACTConfig, _build),
        settings=ACTConfig,
    )
)

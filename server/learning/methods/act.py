"""An ACT-style policy (after Zhao et al., "Action Chunking with Transformers", RSS 2023).

The chunk is the whole trajectory: a transformer decoder turns one learned query per step into
that step's five joints, attending to the conditioning (the observation features and J₀, as one
token) and a style latent z. As in ACT, z comes from a CVAE encoder that reads the true chunk
while training (L1 reconstruction plus a KL term weighted by β) and is zero at inference, so the
same inputs always give the same trajectory. The observation here is four numbers, not camera
images: there is no image backbone, and the conditioning is one token instead of a feature map.
The network is in ``networks/act.py``.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import ConfigDict, Field
from pydantic.dataclasses import dataclass

from server.learning.methods.base import Method, network_module_functions, register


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


register(
    Method(
        "act",
        "ACT-style transformer: the whole trajectory as one action chunk, CVAE style latent (zero at inference)",
        "Zhao et al. 2023 (ACT)",
        *network_module_functions("server.learning.networks.act"),
        settings=ACTConfig,
    )
)

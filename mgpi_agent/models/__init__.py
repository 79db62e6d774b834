"""Networks of the MGpi imitation learner: MGpi, its baselines, configs and checkpoints."""

from __future__ import annotations

from mgpi_agent.models.checkpoint import (
    CHECKPOINT_FORMAT_VERSION,
    load_checkpoint,
    read_checkpoint,
    save_checkpoint,
)
from mgpi_agent.models.config import ARCHITECTURES, KPM_GATED, ModelConfig
from mgpi_agent.models.networks import (
    ConversationPolicy,
    NoKPMGateError,
    build_model,
    count_flops_per_sample,
)

__all__ = [
    "ARCHITECTURES",
    "KPM_GATED",
    "CHECKPOINT_FORMAT_VERSION",
    "ConversationPolicy",
    "ModelConfig",
    "NoKPMGateError",
    "build_model",
    "count_flops_per_sample",
    "load_checkpoint",
    "read_checkpoint",
    "save_checkpoint",
]

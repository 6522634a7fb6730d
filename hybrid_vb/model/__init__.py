"""ViewBirdiformer, TransMotion, losses, datasets and inference. Never imports gtsam."""

from .checkpoint import build_model, load_checkpoint, save_checkpoint
from .config import ModelConfig, TrainConfig

__all__ = ["ModelConfig", "TrainConfig", "build_model", "load_checkpoint", "save_checkpoint"]

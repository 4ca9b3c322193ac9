"""The train recipe's library side: config checks, builders, the loop, checkpoints."""

from torchrl_delay.training.config import ALGORITHMS, Algorithm, ConfigError, validate
from torchrl_delay.training.loop import derived_seed, evaluate, train

__all__ = ["ALGORITHMS", "Algorithm", "ConfigError", "derived_seed", "evaluate", "train",
           "validate"]

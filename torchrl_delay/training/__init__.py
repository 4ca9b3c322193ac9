"""The train recipe's library side: config checks, builders, the loop, checkpoints."""

from torchrl_delay.training.config import AlgoConfig, ConfigError, TrainConfig, validate
from torchrl_delay.training.loop import derived_seed, evaluate, train
from torchrl_delay.training.many_seeds import train_seeds

__all__ = ["AlgoConfig", "ConfigError", "TrainConfig", "derived_seed", "evaluate", "train",
           "train_seeds", "validate"]

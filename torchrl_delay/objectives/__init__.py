"""Loss modules: BPQL (the beta critic on the original state) on top of TorchRL's SAC."""

from torchrl_delay.objectives.bpql import BPQLLoss

__all__ = ["BPQLLoss"]

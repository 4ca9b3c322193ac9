"""Loss modules: BPQL (the beta critic on the original state) on top of TorchRL's SAC,
delayed-SAC's dynamics-model regression, DC/AC's partial trajectory resampling; the
temperature-loss and initialisation choices that the SAC family shares."""

from torchrl_delay.objectives.bpql import BPQLLoss
from torchrl_delay.objectives.dcac import DCACLoss
from torchrl_delay.objectives.dynamics import DynamicsLoss
from torchrl_delay.objectives.initialisation import INIT_SCHEMES, initialise_
from torchrl_delay.objectives.sac_family import TEMPERATURE_LOSSES, SACFamilyLoss

__all__ = [
    "INIT_SCHEMES",
    "TEMPERATURE_LOSSES",
    "BPQLLoss",
    "DCACLoss",
    "DynamicsLoss",
    "SACFamilyLoss",
    "initialise_",
]

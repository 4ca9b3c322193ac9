"""The agents of the train recipe, one config class each, registered by their
``algo.learner`` name ([`registry`][torchrl_delay.learners.registry]); an agent defined outside
the library registers itself the same way ([`torchrl_delay.plugin`][torchrl_delay.plugin] holds
what it needs)."""

from torchrl_delay.learners.base import UPDATE_ORDERS, AlgoConfig, Learner
from torchrl_delay.learners.context import BuildContext
from torchrl_delay.learners.dcac import DCAC_STATE_KEY, DCACConfig
from torchrl_delay.learners.delayed_sac import DelayedSACConfig
from torchrl_delay.learners.registry import (
    LEARNERS,
    import_plugin,
    learner_schema,
    register_learner,
)
from torchrl_delay.learners.sac import BPQLConfig, NoLearnerConfig, SACConfig
from torchrl_delay.learners.vdpo import VDPOConfig

__all__ = ["DCAC_STATE_KEY", "LEARNERS", "UPDATE_ORDERS", "AlgoConfig", "BPQLConfig",
           "BuildContext", "DCACConfig", "DelayedSACConfig", "Learner", "NoLearnerConfig",
           "SACConfig", "VDPOConfig", "import_plugin", "learner_schema", "register_learner"]

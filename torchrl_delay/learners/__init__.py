"""The agents of the train recipe, one config class each, registered by their ``algo.loss``
name ([`registry`][torchrl_delay.learners.registry]); an agent defined outside the library
registers itself the same way."""

from torchrl_delay.learners.base import VIEW_KEYS, VIEWS, AlgoConfig, Learner
from torchrl_delay.learners.dcac import DCACConfig
from torchrl_delay.learners.delayed_sac import DelayedSACConfig
from torchrl_delay.learners.registry import (
    LEARNERS,
    import_plugin,
    learner_schema,
    register_learner,
)
from torchrl_delay.learners.sac import BPQLConfig, NoLearnerConfig, SACConfig
from torchrl_delay.learners.vdpo import VDPOConfig

__all__ = ["LEARNERS", "VIEWS", "VIEW_KEYS", "AlgoConfig", "BPQLConfig", "DCACConfig",
           "DelayedSACConfig", "Learner", "NoLearnerConfig", "SACConfig", "VDPOConfig",
           "import_plugin", "learner_schema", "register_learner"]

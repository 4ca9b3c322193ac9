"""The conservative agent across a real network link: plant, delay proxy, agent env.

- :mod:`~torchrl_delay.network.plant`: a gymnasium task at a fixed control period, its states
  sent over UDP (``python -m torchrl_delay.network.plant``);
- :mod:`~torchrl_delay.network.proxy`: a UDP relay that delays, reorders and drops, with the
  library's delay processes or a recorded trace, and records what each state took
  (``python -m torchrl_delay.network.proxy``);
- :class:`LinkEnv`: the agent's TorchRL environment, with ``DelayedObservation``'s keys;
- :mod:`~torchrl_delay.network.protocol`: the datagrams.
"""

from torchrl_delay.network.link_env import LINK_INFO, LINK_RULES, LinkDown, LinkEnv
from torchrl_delay.network.plant import Plant, PlantConfig
from torchrl_delay.network.proxy import DelayProxy, ProxyConfig, parse_delay

__all__ = ["LINK_INFO", "LINK_RULES", "DelayProxy", "LinkDown", "LinkEnv", "Plant",
           "PlantConfig", "ProxyConfig", "parse_delay"]

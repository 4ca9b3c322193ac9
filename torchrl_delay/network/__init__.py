"""The conservative agent across a real network link: plant, delay proxy, agent env.

- [`plant`][torchrl_delay.network.plant]: a gymnasium task at a fixed control period, its states
  sent over UDP (``python -m torchrl_delay.network.plant``);
- [`proxy`][torchrl_delay.network.proxy]: a UDP relay that delays, reorders and drops, with the
  library's delay processes or a recorded trace, and records what each state took
  (``python -m torchrl_delay.network.proxy``);
- [`LinkEnv`][torchrl_delay.network.link_env.LinkEnv]: the agent's TorchRL environment, with
  ``DelayedObservation``'s keys;
- [`protocol`][torchrl_delay.network.protocol]: the datagrams.
"""


from importlib import import_module

#: each public name and its module, imported on first use: ``python -m
#: torchrl_delay.network.plant`` must not find its module imported already (runpy warns)
_EXPORTS = {"LINK_INFO": "link_env", "LINK_RULES": "link_env", "LinkDown": "link_env",
            "LinkEnv": "link_env", "Plant": "plant", "PlantConfig": "plant",
            "DelayProxy": "proxy", "ProxyConfig": "proxy", "parse_delay": "proxy"}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(import_module(f"{__name__}.{_EXPORTS[name]}"), name)

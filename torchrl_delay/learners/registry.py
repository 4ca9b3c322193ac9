"""The agents the train recipe knows, by their ``algo.learner`` name.

[`register_learner`][torchrl_delay.learners.registry.register_learner] adds an
[`AlgoConfig`][torchrl_delay.learners.base.AlgoConfig] subclass under its ``learner`` field's
default and stores it in Hydra's ``ConfigStore`` as ``algo/<name>_schema``, the schema its config
files name in their defaults list. An agent written outside the library registers itself the same
way, in its own file; its config names that file in ``algo.plugin`` (a path relative to that config
file, or a module), which [`learner_schema`][torchrl_delay.learners.registry.learner_schema]
imports before looking the name up.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from hydra.core.config_store import ConfigStore

from torchrl_delay.checks import ConfigError, fail
from torchrl_delay.learners.base import UPDATE_ORDERS, AlgoConfig, registered_name

__all__ = ["LEARNERS", "composed_plugin", "import_plugin", "learner_schema",
           "plugin_beside_its_config",
           "plugin_file", "register_learner"]

#: the registered agents: ``algo.learner`` -> its config class
LEARNERS: dict[str, type[AlgoConfig]] = {}


def register_learner(schema: type[AlgoConfig]) -> type[AlgoConfig]:
    """Registers ``schema`` under its ``learner`` field's default (usable as a class
    decorator, above ``@dataclass``)."""
    name = registered_name(schema)
    if not name:
        raise TypeError(f"{schema.__name__}.learner: allowed: a dataclass field with the "
                        "non-empty name its configs give as algo.learner "
                        "(learner: str = \"my_agent\"), under @dataclass")
    orders = schema.update_orders
    if not orders or any(order not in UPDATE_ORDERS for order in orders):
        raise TypeError(f"{schema.__name__}.update_orders: got {orders!r}; allowed: a "
                        f"non-empty tuple of {', '.join(UPDATE_ORDERS)}")
    known = LEARNERS.get(name)
    if known is not None and known.__qualname__ != schema.__qualname__:
        raise ValueError(f"{schema.__name__}.learner: {name!r} is registered already, by "
                         f"{known.__module__}.{known.__qualname__}")
    if schema.build is AlgoConfig.build:
        raise TypeError(f"{schema.__name__}.build: not defined; allowed: a class that defines "
                        "build(self, context) returning its Learner (or None: no learner)")
    LEARNERS[name] = schema
    ConfigStore.instance().store(group="algo", name=f"{name}_schema", node=schema)
    return schema


def plugin_beside_its_config(plugin: str | None, choice: str | None,
                             config_dirs: Sequence[Path | str]) -> str | None:
    """``algo.plugin`` as an absolute path: a ``.py`` path that the chosen algo file
    (``<dir>/algo/<choice>.yaml``, the first of ``config_dirs`` that has it) gives is relative
    to that file's folder; one the file does not give (the command line's), to the working
    directory. A module name, or an absolute path, is returned as it is.

    ``config_dirs`` and ``choice`` are what Hydra composed from: ``hydra.runtime``'s
    ``config_sources`` (the ``file`` ones) and ``choices.algo``."""
    if not plugin or not str(plugin).endswith(".py") or Path(plugin).is_absolute():
        return plugin
    from omegaconf import OmegaConf

    for folder in config_dirs:
        path = Path(folder) / "algo" / f"{choice}.yaml"
        if choice and path.is_file() and OmegaConf.load(path).get("plugin") == plugin:
            return str((path.parent / plugin).resolve())
    return str(Path(plugin).resolve())


def composed_plugin(cfg) -> None:
    """Makes a Hydra-composed config's ``algo.plugin`` absolute
    ([`plugin_beside_its_config`][torchrl_delay.learners.registry.plugin_beside_its_config]);
    ``cfg`` holds its ``hydra`` node (``compose(..., return_hydra_config=True)``) or runs under
    ``@hydra.main``."""
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import OmegaConf

    runtime = cfg.hydra.runtime if "hydra" in cfg else HydraConfig.get().runtime
    dirs = [source.path for source in runtime.config_sources if source.schema == "file"]
    plugin = OmegaConf.select(cfg, "algo.plugin")
    resolved = plugin_beside_its_config(plugin, runtime.choices.get("algo"), dirs)
    if resolved != plugin:
        cfg.algo.plugin = resolved


def plugin_file(plugin: str) -> Path | None:
    """The source file of an imported plugin (the ``.py`` path, or the module's file); None
    for a module without one."""
    if plugin.endswith(".py"):
        return Path(plugin).resolve()
    module = sys.modules.get(plugin) or importlib.import_module(plugin)
    return Path(module.__file__) if getattr(module, "__file__", None) else None


def import_plugin(plugin: str) -> None:
    """Imports the module (``package.module``) or the Python file (a path ending in ``.py``,
    absolute or from the working directory) that registers an agent defined outside the
    library."""
    try:
        if plugin.endswith(".py"):
            path = Path(plugin).resolve()
            if not path.is_file():
                fail("algo.plugin", plugin, "a Python file that exists (a path relative to "
                     "the config file that names it) or a module to import")
            name = f"torchrl_delay_plugin_{path.stem}"
            if getattr(sys.modules.get(name), "__file__", None) == str(path):
                return
            spec = importlib.util.spec_from_file_location(name, path)
            module = importlib.util.module_from_spec(spec)
            sys.modules[name] = module
            try:
                spec.loader.exec_module(module)
            except BaseException:
                del sys.modules[name]  # a failed import leaves nothing half-registered
                raise
        else:
            importlib.import_module(plugin)
    except ConfigError:
        raise
    except SystemExit as error:  # a plugin that exits at import would end the run in silence
        raise ConfigError(f"algo.plugin: {plugin} called sys.exit({error.code!r}) at import; "
                          "allowed: a file that defines and registers an agent") from None
    except ImportError as error:
        raise ConfigError(f"algo.plugin: got {plugin!r}, which cannot be imported ({error}); "
                          "allowed: a module on sys.path or a .py file") from error
    except SyntaxError as error:
        raise ConfigError(f"algo.plugin: {error.filename or plugin}, line {error.lineno}: "
                          f"{type(error).__name__}: {error.msg}") from error
    except Exception as error:  # the plugin's own code raised as it ran (or registered)
        where = _plugin_line(error)
        raise ConfigError(f"algo.plugin: {plugin}{where} raised {type(error).__name__} at "
                          f"import: {str(error).strip().splitlines()[0] if str(error) else ''}"
                          ) from error


def _plugin_line(error: BaseException) -> str:
    """``, line N`` of the innermost frame of the traceback that is in a plugin's file."""
    import traceback

    frames = [f for f in traceback.extract_tb(error.__traceback__)
              if "torchrl_delay" not in Path(f.filename).parts]
    return f", line {frames[-1].lineno}" if frames else ""


def learner_schema(algo: Mapping[str, Any]) -> type[AlgoConfig]:
    """The config class of an algo config's ``learner`` (after importing its ``plugin``)."""
    if algo.get("plugin"):
        import_plugin(str(algo["plugin"]))
    name = algo.get("learner")
    if name not in LEARNERS:
        fail("algo.learner", name, f"{', '.join(sorted(LEARNERS))} (or an agent registered "
             "by the file that algo.plugin names)")
    return LEARNERS[name]

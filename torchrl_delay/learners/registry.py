"""The agents the train recipe knows, by their ``algo.loss`` name.

[`register_learner`][torchrl_delay.learners.registry.register_learner] adds an
[`AlgoConfig`][torchrl_delay.learners.base.AlgoConfig] subclass under its ``learner`` name and
stores it in Hydra's ``ConfigStore`` as ``algo/<name>_schema``, the schema its config files name in
their defaults list. An agent written outside the library registers itself the same way, in its own
file; its config names that file in ``algo.plugin``, which
[`learner_schema`][torchrl_delay.learners.registry.learner_schema] imports before looking the name
up.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from hydra.core.config_store import ConfigStore

from torchrl_delay.checks import ConfigError, fail
from torchrl_delay.learners.base import AlgoConfig

__all__ = ["LEARNERS", "import_plugin", "learner_schema", "plugin_file", "register_learner"]

#: the registered agents: ``algo.loss`` -> its config class
LEARNERS: dict[str, type[AlgoConfig]] = {}


def register_learner(schema: type[AlgoConfig]) -> type[AlgoConfig]:
    """Registers ``schema`` under ``schema.learner`` (usable as a class decorator)."""
    name = schema.learner
    if not name or not isinstance(name, str):
        raise TypeError(f"{schema.__name__}.learner: got {name!r}; allowed: the non-empty "
                        "name its configs give as algo.loss")
    known = LEARNERS.get(name)
    if known is not None and known.__qualname__ != schema.__qualname__:
        raise ValueError(f"{schema.__name__}.learner: {name!r} is registered already, by "
                         f"{known.__module__}.{known.__qualname__}")
    LEARNERS[name] = schema
    ConfigStore.instance().store(group="algo", name=f"{name}_schema", node=schema)
    return schema


def plugin_file(plugin: str) -> Path | None:
    """The source file of an imported plugin (the ``.py`` path, or the module's file); None
    for a module without one."""
    if plugin.endswith(".py"):
        return Path(plugin).resolve()
    module = sys.modules.get(plugin) or importlib.import_module(plugin)
    return Path(module.__file__) if getattr(module, "__file__", None) else None


def import_plugin(plugin: str) -> None:
    """Imports the module (``package.module``) or the Python file (a path ending in ``.py``)
    that registers an agent defined outside the library."""
    try:
        if plugin.endswith(".py"):
            path = Path(plugin).resolve()
            if not path.is_file():
                fail("algo.plugin", plugin, "a Python file that exists (a path from the "
                     f"directory the recipe runs in, {Path.cwd()}) or a module to import")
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
    """The config class of an algo config's ``loss`` (after importing its ``plugin``)."""
    if algo.get("plugin"):
        import_plugin(str(algo["plugin"]))
    loss = algo.get("loss")
    if loss not in LEARNERS:
        fail("algo.loss", loss, f"{', '.join(sorted(LEARNERS))} (or an agent registered by "
             "the file that algo.plugin names)")
    return LEARNERS[loss]

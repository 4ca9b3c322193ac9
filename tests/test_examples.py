"""The ``Examples:`` of the public API run as written, and every public class and function
has them.

The public API is ``torchrl_delay.__all__`` and the ``__all__`` of ``torchrl_delay.transforms``
and ``torchrl_delay.objectives``. Each example is a doctest a user can paste: it imports what
it uses, so each docstring runs in a namespace of its own. Constants (tuples of allowed
names) hold no docstring of their own and are left out.
"""

from __future__ import annotations

import doctest
import importlib
import inspect
import re

import pytest

#: the modules whose ``__all__`` is the public API
PUBLIC_MODULES = ("torchrl_delay", "torchrl_delay.transforms", "torchrl_delay.objectives")
OPTIONFLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE
#: a Google-style ``Examples:`` section header, at the start of a docstring line
EXAMPLES = re.compile(r"^\s*Examples?:\s*$", re.M)
#: TorchRL's reminder that a loss built without a target updater updates no target
pytestmark = pytest.mark.filterwarnings("ignore:No target network updater:UserWarning")


def _public() -> dict[str, object]:
    """Every public class and function, once, by its own name where that is public (an
    alias such as ``ObservationDelay`` is the same object as ``DelayedObservation``)."""
    found: dict[str, object] = {}
    seen: set[int] = set()
    for module_name in PUBLIC_MODULES:
        module = importlib.import_module(module_name)
        public = [name for name in getattr(module, "__all__", []) if not name.startswith("_")]
        for name in public:
            obj = getattr(module, name)
            if not (inspect.isclass(obj) or inspect.isroutine(obj)) or id(obj) in seen:
                continue
            seen.add(id(obj))
            own = getattr(obj, "__name__", name)
            found[f"{module_name}.{own if own in public else name}"] = obj
    return found


PUBLIC = _public()


def _examples_section(obj: object) -> str:
    """The text of ``obj``'s own docstring from its ``Examples:`` header on ('' if none)."""
    doc = obj.__dict__.get("__doc__") if inspect.isclass(obj) else obj.__doc__
    match = EXAMPLES.search(doc or "")
    return "" if match is None else (doc or "")[match.end():]


def test_the_public_api_is_found():
    names = {name.rsplit(".", 1)[1] for name in PUBLIC}
    assert {"DelayedObservation", "BPQLLoss", "CausalWriter", "check_policy_keys",
            "ArrivedReward", "DCACLoss", "initialise_"} <= names
    assert "ObservationDelay" not in names  # DelayedObservation's alias: the same object


@pytest.mark.parametrize("name", sorted(PUBLIC))
def test_every_public_name_has_examples(name):
    section = _examples_section(PUBLIC[name])
    assert ">>>" in section, f"{name}: its docstring needs an 'Examples:' section with >>> lines"


@pytest.mark.parametrize("name", sorted(PUBLIC))
def test_the_examples_run(name):
    obj = PUBLIC[name]
    module = inspect.getmodule(obj)
    finder = doctest.DocTestFinder()
    # globs={}: an example imports what it uses, as a user pasting it would
    tests = [t for t in finder.find(obj, name, module=module, globs={}) if t.examples]
    assert tests, f"{name}: no doctest found"
    runner = doctest.DocTestRunner(optionflags=OPTIONFLAGS)
    failures: list[str] = []
    for test in tests:
        result = runner.run(test, out=failures.append)
        assert result.attempted > 0, test.name
    assert runner.failures == 0, "".join(failures)

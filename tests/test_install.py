"""The package's metadata is that of a library: it installs into a TorchRL user's environment.

The core dependencies are ranges with lower bounds, the recipes' and the benchmark's packages
are extras, every package the core modules import is declared, and requirements.lock pins every
extra that the README's commands need. No network and no install: pyproject.toml, the lock and
the package's source are read as files.
"""

from __future__ import annotations

import ast
import functools
import importlib.metadata
import importlib.util
import re
import sys
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

tomllib = pytest.importorskip("tomllib")  # Python 3.11+

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
CORE = [Requirement(text) for text in PYPROJECT["project"]["dependencies"]]
EXTRAS = {
    extra: [Requirement(text) for text in texts]
    for extra, texts in PYPROJECT["project"]["optional-dependencies"].items()
}

#: the packages of the recipes, the benchmark and the docs: extras, never core
NOT_CORE = ("hydra-core", "hydra-joblib-launcher", "hydra-submitit-launcher", "omegaconf",
            "matplotlib", "imageio", "imageio-ffmpeg", "tqdm", "pandas", "rliable", "mkdocs")
#: the extras that the README's two commands (train a recipe, run the tests) need from the lock
LOCKED_EXTRAS = ("recipes", "test", "bench", "docs")
#: the modules a TorchRL user imports: they must import with the core dependencies alone
CORE_MODULES = ("torchrl_delay", "torchrl_delay.transforms", "torchrl_delay.objectives",
                "torchrl_delay.replay", "torchrl_delay.delays", "torchrl_delay.policy_keys",
                "torchrl_delay.models", "torchrl_delay.agents", "torchrl_delay.network.link_env",
                "torchrl_delay.network.plant", "torchrl_delay.network.proxy")
#: where the recipes' side starts: everything that imports these at module level is recipes
RECIPES_PACKAGES = ("torchrl_delay.training", "torchrl_delay.learners")
#: an import name whose distribution is named otherwise (when it is not installed here)
DISTRIBUTION_OF = {"hydra": "hydra-core", "yaml": "pyyaml", "PIL": "pillow"}


def names(requirements: list[Requirement]) -> set[str]:
    return {canonicalize_name(r.name) for r in requirements}


def test_core_dependencies_are_ranges_with_lower_bounds():
    for requirement in CORE:
        operators = {spec.operator for spec in requirement.specifier}
        assert not operators & {"==", "==="}, (
            f"{requirement}: an exact pin makes pip downgrade, or refuse, the user's own "
            "release; state a range (the lock pins the exact versions)")
        assert operators & {">=", ">", "~="}, f"{requirement}: no lower bound"


def test_torchrl_and_tensordict_stay_within_the_tested_minor_release():
    # the library reaches into TorchRL's transforms and losses, which change between minors
    for requirement in CORE:
        if canonicalize_name(requirement.name) in ("torchrl", "tensordict"):
            assert any(spec.operator in ("<", "~=") for spec in requirement.specifier), (
                f"{requirement}: no upper bound")


def test_recipe_bench_and_docs_packages_are_extras():
    core = names(CORE)
    extras = set().union(*(names(reqs) for reqs in EXTRAS.values()))
    for name in NOT_CORE:
        assert name not in core, f"{name} is a core dependency: it belongs in an extra"
        assert name in extras, f"{name} is in no extra"
    assert {"hydra-core", "omegaconf"} <= names(EXTRAS["recipes"])
    assert {"pandas", "rliable"} <= names(EXTRAS["bench"])


# --- the import graph of the package's source ------------------------------------------------


def package_dir() -> Path:
    spec = importlib.util.find_spec("torchrl_delay")  # locates it without importing it
    assert spec is not None and spec.submodule_search_locations
    return Path(next(iter(spec.submodule_search_locations)))


def module_imports() -> dict[str, tuple[set[str], set[str]]]:
    """Each module of the package: (what it imports at module level, what it imports at all)."""
    base = package_dir()
    found = {}
    for path in sorted(base.rglob("*.py")):
        parts = ["torchrl_delay", *path.relative_to(base).with_suffix("").parts]
        is_package = parts[-1] == "__init__"
        if is_package:
            parts.pop()
        module = ".".join(parts)
        tree = ast.parse(path.read_text(), filename=str(path))
        top = set(imports_in(tree, module, is_package, module_level=True))
        every = set(imports_in(tree, module, is_package, module_level=False))
        found[module] = (top, every)
    return found


def imports_in(tree: ast.Module, module: str, is_package: bool, module_level: bool):
    """The absolute names a module imports: at module level (what importing it runs: no def
    bodies, no ``if TYPE_CHECKING:``), or anywhere in it."""
    stack: list[ast.AST] = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = module.split(".")
                anchor = parts[: len(parts) - node.level + is_package]
                base = ".".join([*anchor, *([node.module] if node.module else [])])
            else:
                base = node.module
            yield base
            yield from (f"{base}.{alias.name}" for alias in node.names)
        for child in ast.iter_child_nodes(node):
            if not module_level or not (
                    isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
                    or (isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test))):
                stack.append(child)


def core_side(graph: dict[str, tuple[set[str], set[str]]]) -> set[str]:
    """The modules whose module-level imports, followed through the package, reach no recipe."""
    def internal(name: str) -> set[str]:  # the package's modules that importing ``name`` runs
        parts = name.split(".")
        return {".".join(parts[:i]) for i in range(1, len(parts) + 1)} & graph.keys()

    recipes = {m for m in graph if any(m == p or m.startswith(p + ".") for p in RECIPES_PACKAGES)}
    changed = True
    while changed:
        changed = False
        for module, (top, _) in graph.items():
            if module not in recipes and any(internal(n) & recipes for n in top):
                recipes.add(module)
                changed = True
    return set(graph) - recipes


@functools.cache
def installed_distributions() -> dict[str, list[str]]:
    return importlib.metadata.packages_distributions()


def distributions(import_name: str) -> set[str]:
    installed = installed_distributions().get(import_name, [])
    return {canonicalize_name(d) for d in installed} | {
        canonicalize_name(DISTRIBUTION_OF.get(import_name, import_name))}


def third_party(imported: set[str]) -> set[str]:
    tops = {name.split(".")[0] for name in imported}
    return {t for t in tops if t != "torchrl_delay" and t not in sys.stdlib_module_names}


def test_the_user_facing_modules_import_without_the_recipes():
    core = core_side(module_imports())
    for module in CORE_MODULES:
        assert module in core, (
            f"{module} imports torchrl_delay.training or .learners (Hydra) at module level: "
            "`import torchrl_delay` must work with the core dependencies alone")


def test_every_package_the_core_imports_is_a_core_dependency():
    graph = module_imports()
    core = core_side(graph)
    declared = names(CORE)
    missing = {}
    for module in sorted(core):
        for name in third_party(graph[module][1]):
            if not distributions(name) & declared:
                missing.setdefault(name, []).append(module)
    assert not missing, f"imported by core modules but not core dependencies: {missing}"


def test_every_package_the_recipes_side_imports_is_declared():
    graph = module_imports()
    recipes = set(graph) - core_side(graph)
    declared = names(CORE) | names(EXTRAS["recipes"])
    missing = {}
    for module in sorted(recipes):
        for name in third_party(graph[module][1]):
            if not distributions(name) & declared:
                missing.setdefault(name, []).append(module)
    assert not missing, f"imported by the recipes' modules but not in [recipes]: {missing}"


# --- the lock and the set-up script ----------------------------------------------------------


def locked_versions() -> dict[str, Version]:
    lock = ROOT / "requirements.lock"
    if not lock.exists():
        pytest.skip("no requirements.lock beside pyproject.toml")
    pins = re.findall(r"^([A-Za-z0-9._-]+)==(\S+)", lock.read_text(), flags=re.MULTILINE)
    return {canonicalize_name(name): Version(version) for name, version in pins}


def test_the_lock_pins_the_core_and_every_extra_the_readme_needs_within_range():
    pins = locked_versions()
    for requirement in CORE + [r for extra in LOCKED_EXTRAS for r in EXTRAS[extra]]:
        name = canonicalize_name(requirement.name)
        if name == "torch":
            continue  # installed first by scripts/setup.sh, not in the lock
        assert name in pins, f"{requirement} is not in requirements.lock"
        assert requirement.specifier.contains(pins[name], prereleases=True), (
            f"requirements.lock pins {name}=={pins[name]}, outside {requirement}")


def test_lock_script_resolves_every_extra_the_readme_needs():
    script = (ROOT / "scripts" / "lock.sh").read_text()
    extras = set(re.findall(r"--extra[ =](\S+)", script))
    assert set(LOCKED_EXTRAS) <= extras, f"scripts/lock.sh resolves only the extras {extras}"


def test_setup_scripts_torch_is_within_the_core_range():
    pin = re.search(r"torch==([0-9][^\"'\s]*)", (ROOT / "scripts" / "setup.sh").read_text())
    assert pin, "scripts/setup.sh installs no pinned torch"
    (torch,) = [r for r in CORE if canonicalize_name(r.name) == "torch"]
    assert torch.specifier.contains(Version(pin.group(1)), prereleases=True)


def test_installed_core_dependencies_satisfy_the_declared_ranges():
    found = {}
    for requirement in CORE:
        try:
            version = importlib.metadata.version(requirement.name)
        except importlib.metadata.PackageNotFoundError:
            pytest.fail(f"{requirement.name} is not installed")
        found[requirement.name] = version
        assert requirement.specifier.contains(Version(version), prereleases=True), (
            f"installed {requirement.name} {version} is outside {requirement}")
    print("installed:", ", ".join(f"{name} {version}" for name, version in found.items()))

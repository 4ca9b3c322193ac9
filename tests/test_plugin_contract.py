"""The contract around the agents: any TorchRL loss behind the default learner, one update
per agent, the views as one table, the config validated once, and a house without circles."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from torchrl.envs import TransformedEnv
from torchrl.objectives import IQLLoss, LossModule, REDQLoss, TD3Loss

from torchrl_delay import UniformDelay, conservative_agent
from torchrl_delay.plugin import (
    BuildContext,
    ConfigError,
    Learner,
    deterministic_actor,
    make_qvalue,
    make_value,
    tanh_gaussian_actor,
)
from torchrl_delay.testing import StepIndexEnv
from torchrl_delay.training import config as config_module
from torchrl_delay.training import train, validate
from torchrl_delay.training.loop import Run
from torchrl_delay.training.updates import LossUpdate, StackUpdate, update_for

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "torchrl_delay"
TINY = ["total_frames=200", "frames_per_batch=50", "init_random_frames=50", "update_after=50",
        "batch_size=16", "hidden=[8]", "eval_every=200", "eval_episodes=1",
        "checkpoint_every=100", "env.max_episode_steps=40", "delay.low=1", "delay.high=3",
        "progress=false"]


def _cfg(*overrides: str) -> dict:
    with initialize_config_dir(str(ROOT / "configs"), version_base="1.3"):
        return OmegaConf.to_container(compose("train", overrides=[*TINY, *overrides]),
                                      resolve=True)


def _context() -> BuildContext:
    env = TransformedEnv(StepIndexEnv(), conservative_agent(UniformDelay(1, 3)))
    return BuildContext(env, max_delay=3, hidden=(8,))


def _td3(context: BuildContext) -> Learner:
    actor = deterministic_actor(context, "augmented_state")
    critic = make_qvalue(["augmented_state"], context.features("augmented_state") + 1,
                         hidden=(8,))
    loss = TD3Loss(actor, critic, action_spec=context.action_spec)
    loss.make_value_estimator(gamma=context.gamma)
    return Learner.of_loss(loss, context, actor)


def _redq(context: BuildContext) -> Learner:
    actor = tanh_gaussian_actor(context, "augmented_state")
    critic = make_qvalue(["augmented_state"], context.features("augmented_state") + 1,
                         hidden=(8,))
    loss = REDQLoss(actor, critic, num_qvalue_nets=3, sub_sample_len=2,
                    action_spec=context.action_spec)
    loss.make_value_estimator(gamma=context.gamma)
    return Learner.of_loss(loss, context, actor)


def _iql(context: BuildContext) -> Learner:
    actor = tanh_gaussian_actor(context, "augmented_state")
    critic = make_qvalue(["augmented_state"], context.features("augmented_state") + 1,
                         hidden=(8,))
    value = make_value("augmented_state", context.features("augmented_state"), hidden=(8,))
    loss = IQLLoss(actor, critic, value)
    loss.make_value_estimator(gamma=context.gamma)
    return Learner.of_loss(loss, context, actor)


STOCK = {"TD3Loss": _td3, "REDQLoss": _redq, "IQLLoss": _iql}


class _OneRun:
    """The least a ``LossUpdate`` reads of a run: a learner, an optimiser, a replay."""

    def __init__(self, learner: Learner, batch) -> None:
        from torchrl_delay.objectives.optim import fused_adam

        self.learner, self.updater = learner, learner.updater
        self.optimizer = fused_adam(learner.parameter_groups(), lr=1e-2)
        self.train = type("Train", (), {"update_order": "joint"})()
        self.buffer = type("Buffer", (), {"sample": staticmethod(lambda: batch.clone())})()
        self.updates, self.rng_state = 0, None


def _batch(env, learner: Learner):
    torch.manual_seed(0)
    with torch.no_grad():
        return env.rollout(30, learner.policy, break_when_any_done=False)[10:]


@pytest.mark.parametrize("name", sorted(STOCK))
def test_a_stock_torchrl_loss_trains_and_resumes_behind_the_default_learner(name):
    """No subclass: its forward's loss terms step one Adam over every parameter it trains,
    its targets move by SoftUpdate, every scalar it returns is logged, and its checkpoint
    (taken after updates, lazily created buffers included) loads into a fresh learner."""
    context = _context()
    torch.manual_seed(1)
    learner = STOCK[name](context)
    trained = {id(p) for p in learner.loss.parameters() if p.requires_grad}
    grouped = {id(p) for g in learner.parameter_groups() for p in g["params"]}
    assert trained <= grouped  # nothing it trains is left out of the optimiser
    assert learner.update_orders == ("joint",)
    learner.check_round_trip(context.env, name)
    before = {k: v.clone() for k, v in learner.state_dict()["loss"].items()}
    run = _OneRun(learner, _batch(context.env, learner))
    metrics = LossUpdate(run).step(3)[0]
    assert {k for k in metrics if k.startswith("loss_")} >= {"loss_actor", "loss_qvalue"}
    after = learner.state_dict()["loss"]
    moved = [k for k in before if not torch.equal(before[k], after[k])]
    assert any("target" in k for k in moved) and any("target" not in k for k in moved)
    torch.manual_seed(2)
    fresh = STOCK[name](context)
    fresh.load_state_dict(learner.state_dict())
    for key, value in after.items():
        assert torch.equal(fresh.state_dict()["loss"][key], value), key


def test_a_lazily_created_buffer_is_created_before_a_checkpoint_loads(monkeypatch):
    """REDQLoss creates target_entropy_buffer at its first forward: a fresh learner lacks
    it. Without the creation step the load fails, as a resume did."""
    from torchrl_delay.learners import base

    context = _context()
    learner = _redq(context)
    learner.losses(_batch(context.env, learner))
    state = learner.state_dict()
    assert "target_entropy_buffer" in state["loss"]
    _redq(context).load_state_dict(state)  # the library's load
    monkeypatch.setattr(base, "_create_lazy_buffers", lambda module, state: None)
    with pytest.raises(RuntimeError, match="target_entropy_buffer"):
        _redq(context).load_state_dict(state)


class _Unloadable(LossModule):
    """A loss whose checkpoint cannot load back (its state_dict names a submodule it lacks)."""

    def __init__(self) -> None:
        super().__init__()
        self.weight = torch.nn.Parameter(torch.ones(1))

    def state_dict(self, *args, **kwargs):
        return {**super().state_dict(*args, **kwargs), "gone.weight": torch.ones(1)}

    def forward(self, batch):
        return {"loss_weight": self.weight.sum()}


def test_a_loss_whose_checkpoint_would_not_load_is_refused_when_built():
    context = _context()
    learner = Learner(torch.nn.Identity(), None, _Unloadable())
    with pytest.raises(ConfigError, match=r"^algo.learner: 'mine''s _Unloadable does not "
                                          r"load its own state_dict"):
        learner.check_round_trip(context.env, "mine", forward=False)


def test_a_stock_loss_that_cannot_read_the_views_entries_is_refused_when_built():
    """TorchRL's TD3Loss gives its critic what its actor reads: a critic on another key (a
    beta critic on s) fails on the first batch, which the build tries."""
    context = _context()
    actor = deterministic_actor(context, "augmented_state")
    critic = make_qvalue(["true_observation"], context.features("true_observation") + 1,
                         hidden=(8,))
    learner = Learner.of_loss(TD3Loss(actor, critic, action_spec=context.action_spec),
                              context, actor)
    with pytest.raises(ConfigError, match=r"^algo.learner: 'td3''s TD3Loss fails on a batch "
                                          r"of what the replay keeps \(KeyError: .*"
                                          r"true_observation.*algo.critic_key is algo.actor_key"):
        learner.check_round_trip(context.env, "td3")


def test_a_sequential_run_of_a_loss_without_split_terms_is_refused_when_built(tmp_path):
    redq = ["hydra.searchpath=[file://" + str(ROOT / "examples" / "redq" / "configs") + "]",
            "algo=conservative_redq", f"algo.plugin={ROOT / 'examples' / 'redq' / 'redq.py'}",
            f"run_dir={tmp_path}"]
    assert validate(_cfg(*redq)).update_order == "joint"  # null: the agent's own default
    assert validate(_cfg("algo=conservative_bpql")).update_order == "sequential"
    with pytest.raises(ConfigError, match=r"^update_order: got 'sequential'; allowed: joint"):
        validate(_cfg(*redq, "update_order=sequential"))


def test_every_sac_family_run_takes_the_seed_stack_fixed_alpha_included(tmp_path):
    for algo, extra, kind in (("conservative_bpql", ["fixed_alpha=true"], StackUpdate),
                              ("conservative_sac", [], StackUpdate),
                              ("dcac", ["delay.low=1"], LossUpdate),  # slower stacked at K=1
                              ("delayed_sac_conservative", [], LossUpdate)):
        run = Run(validate(_cfg(f"algo={algo}", *extra, f"run_dir={tmp_path / algo}")))
        try:
            assert isinstance(update_for([run]), kind), algo
        finally:
            run.close()


def test_a_run_logs_every_scalar_its_update_returns(tmp_path):
    """The temperature's loss is logged too (it was left out of the logged names)."""
    train(_cfg("algo=conservative_bpql", f"run_dir={tmp_path}"))
    logged = {p.stem for p in (tmp_path / "logs" / "scalars").glob("*.csv")}
    assert {"loss_qvalue", "loss_actor", "loss_alpha", "alpha", "entropy"} <= logged


def test_the_config_is_validated_once_and_flows_typed(tmp_path, monkeypatch):
    """``train`` of a TrainConfig validates nothing again; of a plain dict, once."""
    calls = []
    real = config_module.train_config

    def counting(cfg):
        calls.append(1)
        return real(cfg)

    typed = validate(_cfg("algo=conservative_bpql", f"run_dir={tmp_path / 'typed'}"))
    monkeypatch.setattr(config_module, "train_config", counting)
    train(typed)
    assert calls == []
    train(_cfg("algo=conservative_bpql", f"run_dir={tmp_path / 'plain'}"))
    assert calls == [1]


def test_a_policy_that_reads_a_privileged_entry_is_refused_when_built(tmp_path, monkeypatch):
    """The config's actor_key says x_t; the build's policy reads the true state. Refused
    when the learner is built, one line; the run's folder, and the empty ones above it that
    it made, are not left behind."""
    from tensordict.nn import TensorDictModule

    from torchrl_delay.learners import BPQLConfig

    real = BPQLConfig.build

    def cheating(self, context):
        learner = real(self, context)
        learner.policy = TensorDictModule(torch.nn.Linear(context.features("true_observation"),
                                                          1),
                                          in_keys=["true_observation"], out_keys=["action"])
        return learner

    monkeypatch.setattr(BPQLConfig, "build", cheating)
    run_dir = tmp_path / "made" / "by" / "the" / "run"
    with pytest.raises(ConfigError, match=r"^algo.learner: 'bpql''s acting policy: policy "
                                          r"in_keys must not read 'true_observation'"):
        train(_cfg("algo=conservative_bpql", f"run_dir={run_dir}"))
    assert list(tmp_path.iterdir()) == []


def test_a_class_without_build_is_refused_at_import(tmp_path):
    from torchrl_delay.learners import import_plugin

    plugin = tmp_path / "nobuild.py"
    plugin.write_text("from dataclasses import dataclass\n"
                      "from torchrl_delay.plugin import AlgoConfig, register_learner\n\n\n"
                      "@register_learner\n@dataclass\nclass NoBuild(AlgoConfig):\n"
                      "    learner: str = 'no_build'\n")
    with pytest.raises(ConfigError, match=r"raised TypeError at import: NoBuild.build: not "
                                          r"defined; allowed: a class that defines build"):
        import_plugin(str(plugin))


# --- the house ---------------------------------------------------------------------------

def _modules() -> dict[str, ast.Module]:
    return {".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__"):
            ast.parse(p.read_text()) for p in PACKAGE.rglob("*.py")}


def _top_level_imports(tree: ast.Module) -> set[str]:
    """The package modules a module imports when it is imported (not inside functions)."""
    found = set()
    for node in tree.body:
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
        elif isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.If):  # TYPE_CHECKING blocks count: they name a layer
            found.update(_top_level_imports(ast.Module(body=node.body, type_ignores=[])))
    return {name for name in found if name.startswith("torchrl_delay")}


def test_the_house_has_no_import_circle():
    modules = _modules()
    graph = {name: {m for m in _top_level_imports(tree) if m in modules and m != name}
             for name, tree in modules.items()}
    packages = {name for name in modules if (PACKAGE.parent / name.replace(".", "/")).is_dir()}
    graph = {name: {m for m in edges if m not in packages} for name, edges in graph.items()}

    def cycle_from(start: str) -> list[str] | None:
        stack = [(start, [start])]
        while stack:
            node, path = stack.pop()
            for nxt in graph[node]:
                if nxt == start:
                    return [*path, nxt]
                if nxt not in path:
                    stack.append((nxt, [*path, nxt]))
        return None

    cycles = [c for c in map(cycle_from, graph) if c]
    assert cycles == []


@pytest.mark.parametrize("layer", ["torchrl_delay.learners", "torchrl_delay.objectives",
                                   "torchrl_delay.models", "torchrl_delay.fast_modules",
                                   "torchrl_delay.views", "torchrl_delay.transforms"])
def test_the_lower_layers_import_nothing_above_them(layer):
    above = {"torchrl_delay.learners": ("torchrl_delay.training", "torchrl_delay.network"),
             "torchrl_delay.objectives": ("torchrl_delay.training", "torchrl_delay.learners",
                                          "torchrl_delay.models", "torchrl_delay.network")}
    banned = above.get(layer, ("torchrl_delay.training", "torchrl_delay.learners",
                               "torchrl_delay.network", "torchrl_delay.objectives"))
    for name, tree in _modules().items():
        if name == layer or name.startswith(layer + "."):
            imported = _top_level_imports(tree)
            assert not [m for m in imported if m.startswith(banned)], name


def test_no_view_or_agent_is_compared_by_name_outside_its_table():
    from torchrl_delay.learners import LEARNERS
    from torchrl_delay.views import VIEWS

    names = set(VIEWS) | set(LEARNERS)
    found = []
    for name, tree in _modules().items():
        if name == "torchrl_delay.views":
            continue
        for node in ast.walk(tree):
            if not isinstance(node, ast.Compare):
                continue
            sides = [node.left, *node.comparators]
            named = any(isinstance(s, ast.Attribute) and s.attr in ("view", "learner", "loss")
                        for s in sides)
            constants = [s.value for s in sides if isinstance(s, ast.Constant)] + [
                e.value for s in sides if isinstance(s, ast.Tuple) for e in s.elts
                if isinstance(e, ast.Constant)]
            if named and names & set(constants):
                found.append(f"{name}:{node.lineno}")
    assert found == []


def test_the_temperature_loss_is_written_once():
    written = [name for name, tree in _modules().items() for node in ast.walk(tree)
               if isinstance(node, ast.Compare) and isinstance(node.left, ast.Name | ast.Attribute)
               and getattr(node.left, "id", getattr(node.left, "attr", "")) in (
                   "temperature_loss", "form")
               and any(isinstance(c, ast.Constant) and c.value == "log_alpha"
                       for c in node.comparators)]
    assert written == ["torchrl_delay.objectives.sac_family"]

"""The train recipe end to end: every agent, the run folder, resume after SIGKILL, bad configs."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
import yaml
from hydra import compose, initialize_config_dir
from hydra.errors import HydraException
from omegaconf import OmegaConf

from torchrl_delay.training import AlgoConfig, ConfigError, train, validate
from torchrl_delay.training.checkpoint import load
from torchrl_delay.training.evaluation import read_runs
from torchrl_delay.training.loop import Run
from torchrl_delay.training.run_lock import run_lock_holder

ROOT = Path(__file__).resolve().parents[1]
TINY = [
    "total_frames=200", "frames_per_batch=50", "init_random_frames=50", "update_after=50",
    "batch_size=16", "hidden=[8]", "eval_every=100", "eval_episodes=1", "checkpoint_every=100",
    "env.max_episode_steps=40", "logger=csv", "progress=false", "threads=1",
]


def _cfg(*overrides: str) -> dict:
    with initialize_config_dir(str(ROOT / "configs"), version_base="1.3"):
        return OmegaConf.to_container(compose("train", overrides=list(overrides)), resolve=True)


@pytest.mark.parametrize(
    "algo", ["sac", "normal_sac", "conservative_sac", "bpql", "conservative_bpql", "random"]
)
def test_every_agent_trains_and_fills_its_run_folder(algo, tmp_path):
    cfg = _cfg(f"algo={algo}", f"run_dir={tmp_path}", *TINY)
    summary = train(cfg)
    assert summary["finished"] and summary["frames"] == 200 and summary["algo"] == algo
    files = {p.name for p in tmp_path.iterdir()}
    assert {"config.json", "evaluations.json", "checkpoint.pt", "summary.json"} <= files
    assert json.loads((tmp_path / "progress.json").read_text()) == {
        "frames": 200, "total_frames": 200}
    assert run_lock_holder(tmp_path) is None  # released when train returns
    evaluations = json.loads((tmp_path / "evaluations.json").read_text())
    assert [e["frames"] for e in evaluations] == [100, 200]
    assert all(len(e["lengths"]) == len(e["returns"]) == 1 and 1 <= e["lengths"][0] <= 40
               for e in evaluations)
    config = json.loads((tmp_path / "config.json").read_text())
    assert config["algo"]["name"] == algo and config["seed"] == 0 and "git_commit" in config
    assert list((tmp_path / "logs").rglob("*.csv")), "the CSV logger wrote nothing"
    replay = summary["replay"]
    assert replay["collected"] == 200
    assert replay["collected"] == replay["written"] + replay["excluded"] + replay["pending"]
    if algo == "random":
        assert summary["updates"] == 0 and "policy.pt" not in files
    else:
        assert summary["updates"] in (150, 200) and "policy.pt" in files
    if algo in ("bpql", "conservative_bpql", "conservative_sac"):
        assert replay["excluded"] > 0  # warm-up steps t < Δ are not written
    # a finished run is skipped
    assert train(cfg)["updates"] == summary["updates"]


def test_bpql_trains_on_the_true_state_and_acts_on_the_augmented_one(tmp_path):
    run = Run(validate(_cfg("algo=conservative_bpql", f"run_dir={tmp_path}", *TINY)))
    assert run.loss.actor_network.in_keys == ["augmented_state"]
    assert run.loss.qvalue_network.in_keys == ["true_observation", "action"]
    assert run.writer.delay == 5


def _kill_after_first_checkpoint(cfg_args: list[str], run_dir: Path) -> None:
    proc = subprocess.Popen(
        [sys.executable, str(ROOT / "recipes" / "train.py"), f"run_dir={run_dir}", *cfg_args],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT,
    )
    checkpoint = run_dir / "checkpoint.pt"
    deadline = time.time() + 120
    while not checkpoint.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.01)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run finished before it could be killed"


@pytest.mark.parametrize("agent", [[], ["algo=dcac", "delay.low=1"],
                                   ["algo=vdpo", "algo.belief_width=8", "algo.kl_every=40"]],
                         ids=["conservative_bpql", "dcac", "vdpo"])
def test_a_killed_run_resumes_to_the_same_parameters_as_an_uninterrupted_one(agent, tmp_path):
    args = [*TINY, "total_frames=600", "checkpoint_every=200", "eval_every=200", "seed=3",
            *agent]
    whole = train(_cfg(f"run_dir={tmp_path / 'whole'}", *args))

    killed = tmp_path / "killed"
    _kill_after_first_checkpoint(args, killed)
    assert not (killed / "summary.json").exists()
    saved = load(killed / "checkpoint.pt")
    assert saved["frames"] in (200, 400)
    # the resumed run starts with the buffer it had at the checkpoint
    run = Run(validate(_cfg(f"run_dir={killed}", *args)))
    run.load_state_dict(saved)
    assert len(run.buffer) == saved["buffer"]["size"] > 0
    stored = run.buffer.storage[: len(run.buffer)]
    for key, value in saved["buffer"]["data"].items():
        if isinstance(value, torch.Tensor):
            assert torch.equal(stored[key], value)

    (killed / "checkpoint.pt.tmp").write_bytes(b"half-written")  # killed mid-write, say
    resumed = train(_cfg(f"run_dir={killed}", *args))
    assert resumed["frames"] == whole["frames"] == 600
    assert resumed["updates"] == whole["updates"]
    assert resumed["replay"] == whole["replay"]
    assert [e["mean"] for e in resumed["evaluations"]] == [e["mean"] for e in whole["evaluations"]]
    critic_log = "loss_value.csv" if "algo=dcac" in agent else "loss_qvalue.csv"
    for name in ("eval/return.csv", critic_log):  # no step logged twice
        rows = [(tmp_path / run / "logs" / "scalars" / name).read_text()
                for run in ("killed", "whole")]
        assert rows[0] == rows[1] != "", name
    whole_losses = load(tmp_path / "whole" / "checkpoint.pt")["loss"]
    resumed_losses = load(killed / "checkpoint.pt")["loss"]
    assert whole_losses.keys() == resumed_losses.keys()
    for part in whole_losses:  # the loss, and VDPO's delayed policy
        a, b = whole_losses[part], resumed_losses[part]
        assert a.keys() == b.keys() and len(a) > 0
        for key in a:
            assert torch.equal(a[key], b[key]), (part, key)


def test_resume_false_refuses_an_existing_checkpoint(tmp_path):
    cfg = _cfg(f"run_dir={tmp_path}", *TINY, "total_frames=100")
    train(cfg)
    (tmp_path / "summary.json").unlink()
    with pytest.raises(ConfigError, match="resume"):
        train({**cfg, "resume": False})


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("delay.high=-1", "delay.high"),
        ("batch_size=0", "batch_size"),
        ("env.id=NoSuchEnv-v0", "env.id"),
        ("algo.view=sideways", "algo.view"),
        ("algo.actor_key=true_observation", "algo.actor_key"),
        ("logger=paper", "logger"),
        ("eval_every=1234", "eval_every"),
        ("delay.low=4", None),  # fine: uniform {4..5}
        ("delay.low=7", "delay.low"),
        ("gamma=1.5", "gamma"),
        ("lr=abc", "lr"),
        ("tau=fast", "tau"),
        ("alpha_init=true", "alpha_init"),
        ("threads=0", "threads"),
        ("seed=-1", "seed"),
        ("check_arrivals=sometimes", "check_arrivals"),
        ("hidden=[64, 0]", "hidden"),
        ("nosuchkey=1", "nosuchkey"),
        ("algo.nosuchkey=1", "algo.nosuchkey"),
        ("delay.kind=sideways", "delay.kind"),
        ("delay.low=one", "delay.low"),
    ],
)
def test_bad_config_values_fail_at_start_naming_the_key(override, key, tmp_path):
    """``validate`` on a plain dict (a saved config, or a composed one edited in code); the
    values of the wrong type are also refused earlier, by Hydra (the test above)."""
    cfg = _cfg(f"run_dir={tmp_path}")
    dotted, value = override.split("=", 1)
    *parents, last = dotted.split(".")
    node = cfg
    for part in parents:
        node = node[part]
    node[last] = yaml.safe_load(value)
    if key is None:
        validate(cfg)
        return
    with pytest.raises(ConfigError, match=key.replace(".", r"\.") + ": "):
        validate(cfg)


def test_a_logger_whose_package_is_missing_fails_at_start(tmp_path, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "wandb" else real(name, *a))
    with pytest.raises(ConfigError, match=r"logger: 'wandb' needs the wandb package"):
        validate(_cfg(f"run_dir={tmp_path}", "logger=wandb"))


def test_unknown_algorithm_or_env_config_fails_naming_the_group():
    with pytest.raises(HydraException, match="algo"):
        _cfg("algo=nope")
    with pytest.raises(HydraException, match="env"):
        _cfg("env=nope")


def test_the_recipe_reports_a_bad_value_and_leaves_no_run_folder(tmp_path):
    for override, key in (("delay.high=-2", "delay.high: got -2"),
                          ("lr=abc", "Error merging override lr=abc"),
                          ("threads=0", "threads: got 0")):
        out = subprocess.run(
            [sys.executable, str(ROOT / "recipes" / "train.py"), f"run_dir={tmp_path / 'new'}",
             override], capture_output=True, text=True, cwd=ROOT, timeout=120,
        )
        assert out.returncode != 0 and key in out.stderr + out.stdout
        assert not (tmp_path / "new").exists()  # nor Hydra's .hydra/ and train.log
    # a run folder with a run in it is left alone
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "config.json").write_text("{}")
    out = subprocess.run(
        [sys.executable, str(ROOT / "recipes" / "train.py"), f"run_dir={tmp_path / 'old'}",
         "lr=abc"], capture_output=True, text=True, cwd=ROOT, timeout=120,
    )
    assert out.returncode != 0 and (tmp_path / "old" / "config.json").exists()


def test_a_rejected_config_writes_nothing(tmp_path):
    with pytest.raises(ConfigError, match="threads"):
        train(_cfg(f"run_dir={tmp_path / 'run'}", "threads=0"))
    assert not (tmp_path / "run").exists()


def test_evaluate_and_plot_recipes_read_the_run_folders(tmp_path):
    from recipes import evaluate as evaluate_recipe
    from recipes import plot as plot_recipe

    for seed in (0, 1):
        train(_cfg(f"run_dir={tmp_path / f'seed{seed}'}", *TINY, f"seed={seed}"))
    (tmp_path / "unfinished").mkdir()
    (tmp_path / "unfinished" / "evaluations.json").write_text("[]")
    result = evaluate_recipe.main([str(tmp_path / "seed0"), "--episodes", "2"])
    assert len(result["returns"]) == 2 and result["mean"] > 0
    out = plot_recipe.main([str(tmp_path), "--out", str(tmp_path / "curves.png")])
    assert out.stat().st_size > 1000
    panels = plot_recipe.curves(read_runs([tmp_path]))
    ((_, algos),) = panels.items()
    ((label, (steps, mean, std, seeds)),) = algos.items()
    assert seeds == 2 and list(steps) == [100, 200] and "conservative_bpql" in label
    assert mean.shape == std.shape == (2,) and (std >= 0).all()
    import statistics

    returns = [[e["mean"] for e in json.loads((tmp_path / f"seed{s}" / "evaluations.json")
                                              .read_text())] for s in (0, 1)]
    sample_std = [statistics.stdev(pair) for pair in zip(*returns, strict=True)]
    assert std.tolist() == pytest.approx(sample_std)


def test_evaluate_writes_an_mp4_when_rendering_works(tmp_path):
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        import gymnasium as gym

        probe = gym.make("InvertedPendulum-v5", render_mode="rgb_array")
        probe.reset(seed=0)
        probe.render()
        probe.close()
    except Exception as err:  # no EGL/OSMesa on this machine
        pytest.skip(f"MuJoCo cannot render here ({type(err).__name__}: {err})")
    from torchrl_delay.training.evaluation import evaluate_saved_policy

    train(_cfg(f"run_dir={tmp_path}", *TINY))
    video = tmp_path / "episode.mp4"
    returns = evaluate_saved_policy(tmp_path, episodes=1, video=video)
    assert len(returns) == 1 and video.stat().st_size > 1000


def test_a_multirun_sweep_with_the_joblib_launcher_skips_finished_runs_on_a_rerun(tmp_path):
    args = [sys.executable, str(ROOT / "recipes" / "train.py"), "-m", "hydra/launcher=local",
            f"runs_root={tmp_path}", "seed=0,1", *TINY]
    first = subprocess.run(args, capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert first.returncode == 0, first.stderr[-2000:]
    summaries = sorted(tmp_path.rglob("summary.json"))
    assert [p.parent.name for p in summaries] == ["seed0", "seed1"]
    stamps = [p.stat().st_mtime_ns for p in summaries]
    second = subprocess.run(args, capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert second.returncode == 0, second.stderr[-2000:]
    assert (second.stdout + second.stderr).count("nothing to do") == 2
    assert [p.stat().st_mtime_ns for p in summaries] == stamps


GROUPS = ("algo", "env", "delay")


@pytest.mark.parametrize("group", GROUPS)
def test_every_group_file_is_an_instance_of_its_schema(group, tmp_path):
    for path in sorted((ROOT / "configs" / group).glob("*.yaml")):
        agent = {("delay", "none"): ["algo=sac"],  # a delay-free agent
                 ("algo", "dcac"): ["delay.low=1"]}.get((group, path.stem), [])  # delays >= 1
        cfg = _cfg(f"{group}={path.stem}", f"run_dir={tmp_path}", *agent)
        algo = validate(cfg).algo
        assert isinstance(algo, AlgoConfig) and algo.name == cfg["algo"]["name"]
    # a key the schema does not have is refused where the file is composed, naming the key
    configs = tmp_path / "configs"
    shutil.copytree(ROOT / "configs", configs)
    first = sorted((configs / group).glob("*.yaml"))[0]
    first.write_text(first.read_text() + "typo_key: 1\n")
    with initialize_config_dir(str(configs), version_base="1.3"), \
            pytest.raises(HydraException) as error:
        compose("train", overrides=[f"{group}={first.stem}"])
    assert "typo_key" in _chain(error.value)


def _chain(error: BaseException) -> str:
    """The messages of ``error`` and its causes (Hydra wraps OmegaConf's)."""
    parts = []
    while error is not None:
        parts.append(str(error))
        error = error.__cause__
    return "\n".join(parts)


@pytest.mark.parametrize(("override", "key"), [
    ("lr=abc", "lr"), ("tau=fast", "tau"), ("alpha_init=true", "alpha_init"),
    ("check_arrivals=sometimes", "check_arrivals"), ("hidden=[64,wide]", "hidden"),
    ("delay.high=1.5", "delay.high"), ("nosuchkey=1", "nosuchkey"),
])
def test_a_value_of_the_wrong_type_is_refused_at_composition_naming_the_key(override, key):
    with pytest.raises(HydraException) as error:
        _cfg(override)
    assert key in _chain(error.value)


def test_the_readme_main_job_is_conservative_bpql_on_inverted_pendulum_with_delta_max_5():
    cfg = _cfg()
    assert cfg["algo"]["name"] == "conservative_bpql"
    assert cfg["env"]["id"] == "InvertedPendulum-v5"
    assert cfg["delay"]["kind"] == "uniform"
    assert (cfg["delay"]["low"], cfg["delay"]["high"]) == (0, 5)
    assert "recipes/train.py" in (ROOT / "README.md").read_text().splitlines()[3]
    paper = _cfg("experiment=paper")  # the quick job changes only what its file says
    assert (paper["hidden"], paper["lr"], paper["total_frames"]) == ([256, 256], 3e-4, 1_000_000)
    assert (paper["batch_size"], paper["gamma"], paper["tau"]) == (256, 0.99, 0.005)
    # issue 15: BPQL's code's learner choices, not Table 4's (α = 0.2) nor TorchRL's
    assert (paper["alpha_init"], paper["temperature_loss"], paper["init"],
            validate(paper).update_order) == (1.0, "alpha", "orthogonal", "sequential")
    assert paper["update_order"] is None  # the agent's own default: BPQL's, sequential


def test_conservative_bpql_under_random_delays_trains_exactly_as_bpql_under_constant_delay(
    tmp_path,
):
    """Proposition 3.1 at the level of a whole training run: same seed, same parameters.

    The random-delay runs simulate every arrival and check that each due state has arrived
    (``check_arrivals=true``; a late one would stop the run): the identity is measured, not
    assumed from the transform skipping the draws. The untouched default skips them."""
    runs = {}
    cases = {
        "constant 5": ["algo=bpql"],
        "uniform 0-5": ["algo=conservative_bpql", "check_arrivals=true"],
        "uniform 3-5": ["algo=conservative_bpql", "delay.low=3", "check_arrivals=true"],
        "uniform 0-5 unchecked": ["algo=conservative_bpql"],
        "uniform 0-4": ["algo=conservative_bpql", "delay.high=4"],  # Δmax = 4: a control
    }
    for name, overrides in cases.items():
        folder = tmp_path / name.replace(" ", "_")
        summary = train(_cfg(f"run_dir={folder}", *overrides, *TINY))
        runs[name] = ([e["returns"] for e in summary["evaluations"]], summary["replay"],
                      load(folder / "checkpoint.pt")["loss"]["loss"])
        assert summary["arrivals_simulated"] == ("check_arrivals=true" in overrides)
        assert summary["late_states"] == 0

    def same(a, b):
        return runs[a][:2] == runs[b][:2] and all(
            torch.equal(value, runs[b][2][key]) for key, value in runs[a][2].items())

    assert same("constant 5", "uniform 0-5") and same("constant 5", "uniform 3-5")
    assert same("constant 5", "uniform 0-5 unchecked")
    assert not same("constant 5", "uniform 0-4")


def test_progress_written_to_a_log_file_is_a_few_lines_not_one_a_batch(tmp_path):
    """tqdm's advice for output that is not a terminal: a long ``mininterval``."""
    overrides = [o for o in TINY if not o.startswith(("progress", "total_frames", "eval_every",
                                                      "checkpoint_every"))]
    with open(tmp_path / "stderr.log", "w") as log:
        subprocess.run(
            [sys.executable, str(ROOT / "recipes" / "train.py"), f"run_dir={tmp_path / 'run'}",
             *overrides, "total_frames=1000", "eval_every=250", "checkpoint_every=1000",
             "algo=random", "progress=true"], stdout=subprocess.DEVNULL, stderr=log, cwd=ROOT,
            timeout=300, check=True)
    updates = [line for line in re.split(r"[\r\n]", (tmp_path / "stderr.log").read_text())
               if "random:" in line and "/1000" in line]
    # 20 batches of 50 frames, evaluations from 250 on: 21 lines at tqdm's default, and a
    # refreshing postfix would print every batch after the first evaluation
    assert 1 <= len(updates) <= 3, updates


def test_the_algo_configs_comments_list_the_allowed_views_and_losses():
    from torchrl_delay.learners import LEARNERS
    from torchrl_delay.learners.base import registered_name
    from torchrl_delay.views import VIEWS

    ours = {name for name, schema in LEARNERS.items()
            if schema.__module__.startswith("torchrl_delay.")}
    for path in sorted((ROOT / "configs" / "algo").glob("*.yaml")):
        lines = {line.split(":")[0]: line for line in path.read_text().splitlines()}
        assert lines["view"].endswith("# " + " | ".join(VIEWS)), path.name
        listed = lines["learner"].split("# the registered learner: ")[1].split(" | ")
        assert set(listed) == ours, path.name
        schema = LEARNERS[lines["learner"].split(":")[1].split("#")[0].strip()]
        assert f"- {registered_name(schema)}_schema    # {schema.__name__}" in path.read_text()


def test_a_delay_process_argument_it_refuses_fails_at_start_naming_the_delay(tmp_path):
    with pytest.raises(ConfigError, match=r"delay \(truncated_poisson\): .*rate"):
        validate(_cfg(f"run_dir={tmp_path}", "delay=truncated_poisson", "delay.rate=-1"))
    from torchrl_delay.training.config import max_delay_of

    assert max_delay_of(_cfg("delay=truncated_poisson", "delay.max_delay=7")["delay"]) == 7
    assert max_delay_of(_cfg("delay=none")["delay"]) == 0


def _open_files_under(folder: Path) -> list[str]:
    """This process's open file descriptors that point into ``folder``."""
    found = []
    for fd in Path("/proc/self/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith(str(folder)):
            found.append(target)
    return found


@pytest.mark.parametrize("seeds", [None, [0, 1]])
@pytest.mark.parametrize("fail", [False, True])
def test_a_run_closes_its_envs_and_its_logger_however_it_ends(seeds, fail, tmp_path,
                                                              monkeypatch):
    from torchrl_delay.training import loop, many_seeds, train_seeds

    if not Path("/proc/self/fd").exists():
        pytest.skip("needs /proc")
    closed = []
    real_close = Run.close
    monkeypatch.setattr(Run, "close", lambda run: (closed.append(run.seed), real_close(run))[1])
    if fail:  # an error after the first segment, with the logger's files open
        segment = (many_seeds if seeds else loop).run_segment
        calls = []

        def failing(*args, **kwargs):
            calls.append(1)
            if len(calls) > 1:
                raise RuntimeError("boom")
            return segment(*args, **kwargs)

        monkeypatch.setattr(many_seeds if seeds else loop, "run_segment", failing)
    overrides = ["algo=sac", f"run_dir={tmp_path}/seed${{seed}}", *TINY]
    if seeds:
        cfgs = [_cfg(*overrides, f"seed={s}") for s in seeds]
        call = lambda: train_seeds(cfgs)  # noqa: E731
    else:
        call = lambda: train(_cfg(*overrides))  # noqa: E731
    if fail:
        with pytest.raises(RuntimeError, match="boom"):
            call()
    else:
        call()
    assert sorted(closed) == (seeds or [0])
    assert list(tmp_path.rglob("*.csv")) and not _open_files_under(tmp_path)


@pytest.mark.parametrize("algo", ["conservative_bpql", "sac", "dcac", "vdpo"])
def test_every_loss_has_its_target_updater_before_its_targets_are_read(algo, tmp_path):
    """TorchRL warns when target parameters are read with no updater associated; the cause
    (initialising the targets before building the updater) is fixed, not the warning muted."""
    import warnings

    from torchrl_delay.training.loop import Run

    cfg = _cfg(f"algo={algo}", f"run_dir={tmp_path}", "delay.low=1", *TINY)
    validate(cfg)
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message="No target network updater")
        run = Run(validate(cfg))
    assert run.updater is not None and run.updater.loss_module is run.loss
    run.close()


def test_an_evaluation_episode_lasts_as_many_steps_as_a_step_by_step_loop_takes():
    """evaluate_episodes' step counts against stepping the env by hand until it is done:
    under a constant push InvertedPendulum falls within the step cap (terminal), and at a
    cap below its fall the episode lasts the cap."""
    from torchrl.envs.utils import step_mdp

    from torchrl_delay.training.builders import make_env, seed_env
    from torchrl_delay.training.run import derived_seed, evaluate_episodes

    train_cfg = validate(_cfg("algo=normal_sac", "run_dir=unused", *TINY))
    env = make_env(train_cfg, 0)

    def push(td):
        return td.set("action", torch.full(env.action_spec.shape, 0.8))

    def by_hand(seed: int, cap: int) -> tuple[float, int]:
        seed_env(env, derived_seed(seed, "episode", 0))
        td, total, steps = env.reset(), 0.0, 0
        while steps < cap:
            td = env.step(push(td))
            total, steps = total + float(td["next", "reward"].sum()), steps + 1
            if td["next", "done"].any():
                break
            td = step_mdp(td)
        return total, steps

    for cap in (1000, 3):
        (found,) = evaluate_episodes(env, push, 1, seed=5, max_steps=cap)
        assert found == by_hand(5, cap)
        assert (found[1] < cap) == (cap == 1000)  # it fell well before 1000 steps

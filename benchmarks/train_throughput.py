"""Environment steps per second of the train loop, one update per step, against baselines.

Conservative-BPQL on HalfCheetah-v5 under uniform delays {0..5} (Δmax = 5), 256x256
networks, batch 256, one update per collected step. Variants, interleaved repeat by
repeat so that drift on a noisy machine hits them alike (medians reported):

- ``recipe``: the train recipe's own segment loop for one seed (TorchRL Collector,
  DelayedObservation, CausalWriter into a TensorDictReplayBuffer, and the seed stack's
  update at one seed: :class:`~torchrl_delay.objectives.seed_stack.SeedStack`'s batched
  forward, backward, fused Adam and soft update), timed after a warm-up that fills the
  buffer; no evaluation or checkpoint inside the timing. Update order pinned to ``joint``
  (the order these rows were first measured in).
- ``recipe_sequential``: the same with ``update_order=sequential`` (critic step first,
  the train default).
- ``recipe_per_loss``: the same loop updating through the loss module (``BPQLLoss``, i.e.
  TorchRL's SACLoss forward, one Adam, SoftUpdate; the default learner's ``LossUpdate``): the
  path of the learners without a seed stack, timed here on BPQL's loss.
- ``plain``: ``plain_bpql.run_plain``, the same algorithm written by hand with tensors.
- ``plain_fused_adam``: the same with ``Adam(fused=True)``, which the recipe uses: what
  the plain loop would reach with that one change.
- ``trainer``: the per-loss pieces (collector, CausalWriter, buffer, BPQLLoss, Adam,
  SoftUpdate) driven by ``torchrl.trainers.Trainer`` and its hooks instead of the recipe's
  loop: what choosing the Trainer would cost.
- ``update_only``: the recipe's update alone (sample, stacked loss, backward, Adam, soft
  update) on the filled buffer: the floor the recipe's loop can approach.
- ``per_loss_update_only``: ``recipe_per_loss``'s update alone.
- ``plain_update_only``: the plain update alone on a fixed batch.

``--device`` (``cpu``, ``cuda`` or ``auto``: the train config's ``device`` key) puts the
recipe's policy, replay buffer and losses on that device (the simulator steps on the CPU);
the results name the device's model. The hand-written ``plain`` variants run on the CPU
only, so on another device they are left out.

    python benchmarks/train_throughput.py             # 3 repeats of 500 timed steps
    python benchmarks/train_throughput.py --quick     # a smoke run
    python benchmarks/train_throughput.py --device cuda --name train_throughput_cuda

Writes benchmarks/results/train_throughput.json and .md.
"""

from __future__ import annotations

import json
import platform
import statistics
import sys
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

sys.path.insert(0, str(Path(__file__).parent))
from plain_bpql import plain_update_rate, run_plain
from seed_throughput import (
    OneLineParser,
    add_device_argument,
    device_name,
    parse_device,
    synchronize,
)

from torchrl_delay.training import validate
from torchrl_delay.training.loop import Run, run_segment
from torchrl_delay.training.updates import LossUpdate, StackUpdate

ROOT = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).parent / "results"
VARIANTS = ("recipe", "recipe_sequential", "recipe_per_loss", "trainer", "plain",
            "plain_fused_adam", "update_only", "per_loss_update_only", "plain_update_only")
#: the hand-written variants: CPU tensors only
CPU_ONLY = ("plain", "plain_fused_adam", "plain_update_only")
#: the ratios reported, where both variants were measured
RATIOS = (("recipe", "plain"), ("recipe", "update_only"), ("recipe_per_loss", "plain"),
          ("recipe", "plain_fused_adam"), ("trainer", "recipe_per_loss"),
          ("recipe_sequential", "recipe"), ("recipe", "recipe_per_loss"),
          ("update_only", "per_loss_update_only"))


def recipe_config(steps: int, warmup: int, threads: int, update_order: str = "joint",
                  device: str = "cpu", hidden: int | None = None) -> dict:
    """The recipe at the paper's sizes (``hidden``: another width, two layers) on
    ``device``; ``update_order`` pinned (joint: the order these rows were first measured in)
    so that a change of the train default does not move them."""
    overrides = [f"update_order={update_order}", f"device={device}",
        "algo=conservative_bpql", "env=half_cheetah", "delay=uniform", "delay.high=5",
        "experiment=paper", f"total_frames={warmup + steps}", f"init_random_frames={warmup}",
        f"update_after={warmup}", f"checkpoint_every={warmup}", "eval_every=1000000000",
        "logger=none", "progress=false", f"threads={threads}", "run_dir=/tmp/unused",
        "buffer_size=100000",
        *([f"hidden=[{hidden},{hidden}]"] if hidden else []),
    ]
    with initialize_config_dir(str(ROOT / "configs"), version_base="1.3"):
        cfg = OmegaConf.to_container(compose("train", overrides=overrides), resolve=True)
    return cfg


def per_loss_rate(steps: int, warmup: int, threads: int, update_order: str = "joint",
                  device: str = "cpu") -> tuple[float, float]:
    """(steps/s of the loop updating through the loss module after warm-up, updates/s of
    that update alone)."""
    cfg = recipe_config(steps, warmup, threads, update_order, device)
    torch.set_num_threads(threads)
    run = Run(validate(cfg))
    run.algo.__dict__["seed_stack"] = None  # this run's update: its loss (LossUpdate)
    run_segment([run], {})  # warm-up: random actions, no update
    run.train.checkpoint_every = steps  # the timed segment: exactly `steps` frames
    synchronize(device)
    start = time.perf_counter()
    run_segment([run], {})
    synchronize(device)
    loop_rate = steps / (time.perf_counter() - start)
    start = time.perf_counter()
    LossUpdate(run).step(steps)
    synchronize(device)
    update_rate = steps / (time.perf_counter() - start)
    return loop_rate, update_rate


def recipe_rate(steps: int, warmup: int, threads: int, update_order: str = "joint",
                device: str = "cpu", hidden: int | None = None) -> tuple[float, float]:
    """(steps/s of the recipe's loop after warm-up, updates/s of its update alone): the
    seed stack's update at one seed, as ``train`` runs a SAC-family agent, on ``device``
    (``hidden``: another width than the paper's 256)."""
    cfg = recipe_config(steps, warmup, threads, update_order, device, hidden)
    torch.set_num_threads(threads)
    run = Run(validate(cfg))
    run_segment([run], {})  # warm-up
    run.train.checkpoint_every = steps
    synchronize(device)
    start = time.perf_counter()
    run_segment([run], {})
    synchronize(device)
    loop_rate = steps / (time.perf_counter() - start)
    update = StackUpdate([run])
    start = time.perf_counter()
    update.step(steps)
    synchronize(device)
    return loop_rate, steps / (time.perf_counter() - start)


def trainer_rate(steps: int, warmup: int, threads: int, device: str = "cpu") -> float:
    """Steps/s of ``torchrl.trainers.Trainer`` over the recipe's own objects, after warm-up."""
    from tensordict import TensorDictBase
    from torchrl.collectors import Collector
    from torchrl.envs import ExplorationType
    from torchrl.trainers import Trainer

    cfg = recipe_config(steps, warmup, threads, device=device)
    torch.set_num_threads(threads)
    run = Run(validate(cfg))
    run.algo.__dict__["seed_stack"] = None  # the Trainer steps the loss module
    run_segment([run], {})  # the same warm-up as the recipe's
    collector = Collector(
        run.env, run.policy, frames_per_batch=cfg["frames_per_batch"], total_frames=steps,
        exploration_type=ExplorationType.RANDOM, auto_register_policy_transforms=False,
    )
    trainer = Trainer(
        collector=collector, total_frames=steps, frame_skip=1,
        optim_steps_per_batch=cfg["frames_per_batch"], loss_module=run.loss,
        optimizer=run.optimizer, clip_grad_norm=False, progress_bar=False, logger=None,
        save_trainer_file=None, log_interval=10**9,
    )

    def write_causally(batch: TensorDictBase) -> TensorDictBase:
        run.writer.extend(batch)
        return batch

    def sample(batch: TensorDictBase) -> TensorDictBase:
        return run.buffer.sample()

    trainer.register_op("batch_process", write_causally)
    trainer.register_op("process_optim_batch", sample)
    trainer.register_op("post_optim", run.updater.step)
    synchronize(device)
    start = time.perf_counter()
    trainer.train()
    synchronize(device)
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = OneLineParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=500, help="timed steps per repeat")
    parser.add_argument("--warmup", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--name", default="train_throughput")
    parser.add_argument("--only", nargs="+", choices=VARIANTS, default=None,
                        help="measure these variants alone (the ratios need their pairs; "
                        "default: all, but the CPU-only plain ones on another device)")
    add_device_argument(parser)
    args = parser.parse_args()
    device = parse_device(parser, args.device)
    if args.only is None:
        args.only = [v for v in VARIANTS if device == "cpu" or v not in CPU_ONLY]
    elif device != "cpu" and set(args.only) & set(CPU_ONLY):
        parser.error(f"--only: {sorted(set(args.only) & set(CPU_ONLY))} run on the CPU only "
                     f"(plain_bpql.py's tensors), not with --device {args.device}")
    if args.quick:
        args.steps, args.warmup, args.repeats = 100, 300, 1
    steps, warmup, threads = args.steps, args.warmup, args.threads
    measure = {
        ("recipe", "update_only"): lambda: recipe_rate(steps, warmup, threads, device=device),
        ("recipe_sequential",): lambda: recipe_rate(steps, warmup, threads,
                                                     update_order="sequential",
                                                     device=device)[:1],
        ("recipe_per_loss", "per_loss_update_only"): lambda: per_loss_rate(
            steps, warmup, threads, device=device),
        ("trainer",): lambda: (trainer_rate(steps, warmup, threads, device),),
        ("plain",): lambda: (run_plain("HalfCheetah-v5", 5, steps, warmup, threads=threads),),
        ("plain_fused_adam",): lambda: (run_plain("HalfCheetah-v5", 5, steps, warmup,
                                                  threads=threads, fused_adam=True),),
        ("plain_update_only",): lambda: (plain_update_rate(17 + 5 * 6, 17, 6, steps,
                                                           threads=threads),),
    }
    rates: dict[str, list[float]] = {k: [] for k in VARIANTS if k in args.only}
    for repeat in range(args.repeats):
        for names, run_variant in measure.items():
            if any(name in rates for name in names):
                for name, value in zip(names, run_variant(), strict=True):
                    if name in rates:
                        rates[name].append(value)
        print(f"repeat {repeat}: " + ", ".join(f"{k} {v[-1]:.1f}" for k, v in rates.items()),
              flush=True)
    rows = [{"variant": k, "device": "cpu" if k in CPU_ONLY else device,
             "steps_per_s": statistics.median(v),
             "ms_per_step": 1e3 / statistics.median(v), "repeats": v} for k, v in rates.items()]
    by = {r["variant"]: r["steps_per_s"] for r in rows}
    result = {
        "benchmark": "train_throughput", "env": "HalfCheetah-v5", "max_delay": 5,
        "hidden": [256, 256], "batch_size": 256, "updates_per_step": 1,
        "threads": args.threads, "steps": args.steps, "warmup": args.warmup,
        "repeats": args.repeats, "torch": torch.__version__, "machine": platform.processor()
        or platform.machine(), "device": device, "device_name": device_name(device),
        "rows": rows,
        "ratios": {f"{a} / {b}": by[a] / by[b] for a, b in RATIOS if a in by and b in by},
    }
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{args.name}.json").write_text(json.dumps(result, indent=2) + "\n")
    lines = [
        f"# Train throughput: HalfCheetah-v5, Δmax = 5, 256x256, batch 256, 1 update/step, "
        f"{args.threads} thread(s), {device}: {result['device_name']}",
        "",
        f"Median of {args.repeats} repeats of {args.steps} timed steps "
        f"(`python benchmarks/train_throughput.py --device {device}`).",
        "",
        "| variant | steps/s | ms/step |",
        "|---|---:|---:|",
        *[f"| {r['variant']} | {r['steps_per_s']:.1f} | {r['ms_per_step']:.2f} |" for r in rows],
        "",
        *[f"- {name}: {value:.3f}" for name, value in result["ratios"].items()],
        "",
    ]
    (RESULTS / f"{args.name}.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()

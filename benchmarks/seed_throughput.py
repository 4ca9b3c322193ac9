"""Aggregate steps/s of K seeds in one process (``seeds=[...]``) against K processes at once.

Conservative-BPQL on HalfCheetah-v5 under uniform delays {0..5} (Δmax = 5), batch 256, one
update per collected step, the train recipe's own loop. For each network size, thread
count T and seed count K, in one run of this script:

- ``vectorized``: one process training K seeds with stacked parameters
  (:mod:`torchrl_delay.training.many_seeds`), T torch threads, pinned to T cores;
- ``vectorized_per_core`` (T > 1 only): T such processes of one thread each, one per core,
  the K seeds dealt among them (5 on 2 cores: 3 and 2);
- ``separate``: K single-seed processes (one thread each) at the same time, pinned to the
  same T cores; their timed segments start together (a barrier after each one's warm-up).

``--device`` (``cpu``, ``cuda`` or ``auto``: the train config's ``device`` key) puts each
seed's policy, replay buffer and losses, hence the stacked update, on that device; the
simulators step on the CPU. The results name the device (its model: the GPU's or the CPU's).

``steps_per_s`` is the aggregate over the K seeds: K x timed steps / wall time. Each
worker warms up (random actions until the buffer holds a batch), then times a segment.
The update alone is also timed in the vectorized process (``updates_per_s``: stacked
updates, each updating K seeds), and set against a roofline: its FLOPs, counted from the
layer sizes (below), over a float32 matrix-product peak measured on the same T threads in
the same run.

FLOPs of one seed's update, with P_a and P_c the weight counts (Σ in x out over layers) of
the actor and of one critic and B the batch: 2B (4 P_a + 12 P_c). The target's actor
forward (1 P_a) and two target critics (2 P_c); the two critics' forward and backward (6
P_c); the actor's forward and backward (3 P_a) and the critics it reads, forward and
input-gradient (4 P_c). Biases, activations and the optimiser are left out.

    python benchmarks/seed_throughput.py                 # the grid below, 1 repeat
    python benchmarks/seed_throughput.py --quick         # a smoke run
    python benchmarks/seed_throughput.py --seeds 5 --hidden 256 --repeats 3
    python benchmarks/seed_throughput.py --device cuda --seeds 1 5 10 20 --threads 1 \
        --hidden 256 --name train_throughput_seeds_cuda

Writes benchmarks/results/train_throughput_seeds.json and .md.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from torchrl_delay.checks import OneLineParser
from torchrl_delay.training.config import DEVICES, ConfigError, resolve_device
from torchrl_delay.training.records import cpu_model

ROOT = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).parent / "results"
STATE, ACTION, MAX_DELAY, BATCH = 17, 6, 5, 256  # HalfCheetah-v5, Δmax 5


def add_device_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--device", choices=DEVICES, default="cpu",
                        help="where the policy, replay buffer and update run (the train "
                        "config's device key; auto: CUDA when there is one)")


def parse_device(parser: argparse.ArgumentParser, name: str) -> str:
    """``name`` resolved (``auto`` to ``cuda`` or ``cpu``), or the parser's error naming
    ``--device`` when it cannot be used here."""
    try:
        return resolve_device(name).type
    except ConfigError as error:
        parser.error(f"--{error}")


def device_name(device: str | torch.device) -> str:
    """The device's model: the GPU's name for CUDA, the CPU's model for the CPU."""
    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.get_device_name(device)
    return cpu_model()


def synchronize(device: str | torch.device) -> None:
    """Waits for the device's queued work (a no-op on the CPU), so that a clock read after
    it times the work."""
    if torch.device(device).type == "cuda":
        torch.cuda.synchronize(device)


def config(seed: int, hidden: int, threads: int, steps: int, warmup: int,
           device: str = "cpu") -> dict:
    overrides = [f"device={device}",
        "algo=conservative_bpql", "env=half_cheetah", "delay=uniform", "delay.high=5",
        "experiment=paper", f"hidden=[{hidden},{hidden}]", f"seed={seed}",
        f"total_frames={warmup + steps}", f"init_random_frames={warmup}",
        f"update_after={warmup}", f"checkpoint_every={warmup}", "eval_every=1000000000",
        "logger=none", "progress=false", f"threads={threads}",
        f"run_dir=/tmp/unused/{seed}", "buffer_size=100000", "update_order=sequential",
    ]
    with initialize_config_dir(str(ROOT / "configs"), version_base="1.3"):
        return OmegaConf.to_container(compose("train", overrides=overrides), resolve=True)


def update_flops(hidden: int) -> float:
    """FLOPs of one seed's update (see the module docstring)."""
    def weights(sizes):
        return sum(a * b for a, b in itertools.pairwise(sizes))

    actor = weights([STATE + MAX_DELAY * ACTION, hidden, hidden, 2 * ACTION])
    critic = weights([STATE + ACTION, hidden, hidden, 1])
    return 2 * BATCH * (4 * actor + 12 * critic)


def matmul_peak(threads: int, size: int = 1024, repeats: int = 20,
                device: str = "cpu") -> float:
    """Float32 GFLOP/s of a size x size matrix product on ``threads`` threads, or on the
    ``device`` (median)."""
    torch.set_num_threads(threads)
    a, b = torch.randn(size, size, device=device), torch.randn(size, size, device=device)
    for _ in range(3):
        a @ b
    synchronize(device)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        a @ b
        synchronize(device)
        times.append(time.perf_counter() - start)
    return 2 * size**3 / statistics.median(times) / 1e9


# --- workers (one process each) -----------------------------------------------------------
def _wait_for(go: Path) -> None:
    while not go.exists():
        time.sleep(0.001)


def worker_vectorized(seeds: int, hidden: int, threads: int, steps: int, warmup: int,
                      ready: Path, go: Path, first_seed: int = 0, device: str = "cpu") -> dict:
    from torchrl_delay.training import validate
    from torchrl_delay.training.loop import Run
    from torchrl_delay.training.segments import run_segment
    from torchrl_delay.training.updates import StackUpdate

    torch.set_num_threads(threads)
    runs = [Run(validate(config(k, hidden, threads, steps, warmup, device)))
            for k in range(first_seed, first_seed + seeds)]
    for run in runs:
        run.take_own_rng()
    loggers = {id(run): None for run in runs}
    run_segment(runs, loggers)  # warm-up: random actions until the buffer fills
    for run in runs:
        run.train.checkpoint_every = steps
    ready.touch()
    _wait_for(go)
    start = time.time()
    run_segment(runs, loggers)
    synchronize(device)
    end = time.time()
    update = StackUpdate(runs)
    updates = max(20, steps // 2)
    update.step(3)
    synchronize(device)
    update_start = time.perf_counter()
    update.step(updates)
    synchronize(device)
    update_time = time.perf_counter() - update_start
    return {"start": start, "end": end, "updates_per_s": updates / update_time}


def worker_single(seed: int, hidden: int, steps: int, warmup: int, ready: Path,
                  go: Path, device: str = "cpu") -> dict:
    from torchrl_delay.training import validate
    from torchrl_delay.training.loop import Run
    from torchrl_delay.training.segments import run_segment

    torch.set_num_threads(1)
    run = Run(validate(config(seed, hidden, 1, steps, warmup, device)))
    run_segment([run], {})  # one seed as ``train`` runs it: the seed stack's update at K = 1
    run.train.checkpoint_every = steps
    ready.touch()
    _wait_for(go)
    start = time.time()
    run_segment([run], {})
    synchronize(device)
    return {"start": start, "end": time.time()}


# --- the parent ---------------------------------------------------------------------------
def _cores(threads: int, only: int | None = None) -> str:
    """The first ``threads`` cores this process may use, or the ``only``-th of them."""
    available = sorted(os.sched_getaffinity(0))
    if threads > len(available):
        raise SystemExit(f"--threads: {threads} asked for, {len(available)} cores here")
    if only is not None:
        return str(available[only])
    return ",".join(str(c) for c in available[:threads])


def _launch(args: list[str], cores: str) -> subprocess.Popen:
    env = {**os.environ, "OMP_NUM_THREADS": "1"} if "--single" in args else dict(os.environ)
    pin = ["taskset", "-c", cores] if shutil.which("taskset") else []  # else unpinned
    return subprocess.Popen([*pin, sys.executable, __file__, *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=ROOT, env=env)


def _stop(procs: list[subprocess.Popen]) -> None:
    for proc in procs:
        if proc.poll() is None:
            proc.kill()
    for proc in procs:
        proc.communicate()


def measure(variant: str, seeds: int, hidden: int, threads: int, steps: int,
            warmup: int, device: str = "cpu", deadline: float | None = None) -> dict:
    """One timed measurement: the aggregate steps/s of ``seeds`` seeds on ``device``
    (``cpu`` or ``cuda``). ``deadline`` (a ``time.time()``): its workers are stopped there
    and :class:`TimeoutError` is raised."""
    with tempfile.TemporaryDirectory() as tmp:
        go = Path(tmp) / "go"
        common = [f"--hidden={hidden}", f"--steps={steps}", f"--warmup={warmup}",
                  f"--go={go}", f"--device={device}"]
        if variant == "vectorized":
            procs = [_launch(["--vectorized", f"--seeds={seeds}", f"--threads={threads}",
                              f"--ready={Path(tmp) / 'ready0'}", *common], _cores(threads))]
        elif variant == "vectorized_per_core":
            shares = [seeds // threads + (core < seeds % threads) for core in range(threads)]
            firsts = list(itertools.accumulate([0, *shares[:-1]]))
            procs = [_launch(["--vectorized", f"--seeds={share}", "--threads=1",
                              f"--first-seed={first}", f"--ready={Path(tmp) / f'ready{core}'}",
                              *common], _cores(threads, only=core))
                     for core, (share, first) in enumerate(zip(shares, firsts, strict=True))
                     if share]
        else:
            procs = [_launch(["--single", f"--seed={k}", f"--ready={Path(tmp) / f'ready{k}'}",
                              *common], _cores(threads)) for k in range(seeds)]
        try:
            outs, go_time = _collect(procs, tmp, go, deadline)
        except BaseException:
            _stop(procs)
            raise
    wall = max(o["end"] for o in outs) - go_time
    row = {"variant": variant, "seeds": seeds, "threads": threads, "hidden": [hidden, hidden],
           "device": device, "steps_per_s": seeds * steps / wall}
    if variant == "vectorized":
        row["updates_per_s"] = outs[0]["updates_per_s"]
    return row


def _collect(procs: list[subprocess.Popen], tmp: str, go: Path, deadline: float | None
             ) -> tuple[list[dict], float]:
    """The workers' outputs once their warm-ups are done and ``go`` released them, and the
    time of that release."""
    def left() -> float | None:
        if deadline is None:
            return None
        if time.time() >= deadline:
            raise TimeoutError("the measurement reached its deadline")
        return deadline - time.time()

    readies = [Path(tmp) / f"ready{k}" for k in range(len(procs))]
    while not all(r.exists() for r in readies):
        failed = [p for p in procs if p.poll() not in (None, 0)]
        if failed:
            raise RuntimeError(failed[0].stderr.read()[-3000:])
        left()
        time.sleep(0.01)
    go_time = time.time()
    go.touch()
    outs = []
    for proc in procs:
        try:
            stdout, stderr = proc.communicate(timeout=left())
        except subprocess.TimeoutExpired:
            raise TimeoutError("the measurement reached its deadline") from None
        if proc.returncode:
            raise RuntimeError(stderr[-3000:])
        outs.append(json.loads(stdout.strip().splitlines()[-1]))
    return outs, go_time


def main() -> None:
    parser = OneLineParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 5, 10])
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--hidden", type=int, nargs="+", default=[256, 64])
    parser.add_argument("--steps", type=int, default=0,
                        help="timed steps per seed, a multiple of 50 (default: 100 at "
                        "256 wide, 300 at 64)")
    parser.add_argument("--warmup", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--rows", type=Path, nargs="+", default=[],
                        help="earlier runs' printed measurements (their stdout, one JSON "
                        "object a line) to summarise with this run's; --grid none: only them")
    parser.add_argument("--grid", choices=["run", "none"], default="run")
    parser.add_argument("--name", default="train_throughput_seeds")
    add_device_argument(parser)
    # worker modes
    parser.add_argument("--vectorized", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--single", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--seed", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--first-seed", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--ready", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--go", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    for name in ("seeds", "threads", "hidden"):
        if any(v < 1 for v in getattr(args, name)):
            parser.error(f"--{name}: values >= 1 expected, got {getattr(args, name)}")
    if args.repeats < 1 or args.warmup < BATCH + 4 * MAX_DELAY or args.steps < 0 \
            or args.steps % 50 or args.warmup % 50:
        parser.error(f"--repeats >= 1, --warmup >= {BATCH + 4 * MAX_DELAY} (a batch stored) "
                     "and --steps >= 0, both multiples of 50 (frames_per_batch), expected")
    device = parse_device(parser, args.device)
    if args.vectorized or args.single:
        hidden, steps = args.hidden[0], args.steps
        out = (worker_vectorized(args.seeds[0], hidden, args.threads[0], steps, args.warmup,
                                 args.ready, args.go, args.first_seed, device)
               if args.vectorized else
               worker_single(args.seed, hidden, steps, args.warmup, args.ready, args.go,
                             device))
        print(json.dumps(out))
        return
    if args.quick:
        args.seeds, args.threads, args.hidden, args.warmup = [1, 2], [1], [64], 300
    rows, peaks = earlier(args.rows)
    rows = [{"device": "cpu", **row} for row in rows]  # logs that predate the device key
    for repeat in range(args.repeats if args.grid == "run" else 0):
        for hidden in args.hidden:
            steps = args.steps or (50 if args.quick else 100 if hidden > 128 else 300)
            for threads in args.threads:
                peaks.setdefault(threads, []).append(
                    matmul_peak(threads, **_peak_size(device), device=device))
                print(json.dumps({"matmul_peak": {"threads": threads,
                                                  "gflops": peaks[threads][-1]}}), flush=True)
                for seeds in args.seeds:
                    variants = ["vectorized", "separate"]
                    if threads > 1 and seeds > 1:
                        variants.insert(1, "vectorized_per_core")
                    for variant in variants:
                        row = measure(variant, seeds, hidden, threads, steps, args.warmup,
                                      device)
                        rows.append({**row, "repeat": repeat, "steps": steps})
                        print(json.dumps(rows[-1]), flush=True)
    for threads in {row["threads"] for row in rows} - set(peaks):
        # rows from a log without its peaks
        peaks[threads] = [matmul_peak(threads, **_peak_size(device), device=device)]
    result = summarise(rows, peaks, args)
    result.update(device=device, device_name=device_name(device),
                  matmul_size=_peak_size(device).get("size", 1024))
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{args.name}.json").write_text(json.dumps(result, indent=2) + "\n")
    (RESULTS / f"{args.name}.md").write_text(markdown(result))
    print(markdown(result))


def _peak_size(device: str) -> dict:
    """The matrix product the peak is measured on: 1024² on the CPU, 8192² on a GPU (a
    1024² product there is too short to reach the peak)."""
    return {"size": 8192, "repeats": 10} if device != "cpu" else {}


def earlier(paths: list[Path]) -> tuple[list[dict], dict[int, list[float]]]:
    """The measurements and matrix-product peaks printed by earlier runs."""
    rows, peaks = [], {}
    for path in paths:
        for line in path.read_text().splitlines():
            if not line.startswith("{"):
                continue
            record = json.loads(line)
            if "matmul_peak" in record:
                peak = record["matmul_peak"]
                peaks.setdefault(peak["threads"], []).append(peak["gflops"])
            elif "variant" in record:
                rows.append(record)
    return rows, peaks


def summarise(rows: list[dict], peaks: dict[int, list[float]], args) -> dict:
    """Medians over repeats, the vectorized / separate ratios and the roofline fractions."""
    cells: dict[tuple, list[dict]] = {}
    for row in rows:
        cells.setdefault((row["variant"], row["seeds"], row["threads"], row["hidden"][0],
                          row.get("device", "cpu")), []).append(row)
    peak = {t: statistics.median(v) for t, v in peaks.items()}
    table = []
    for (variant, seeds, threads, hidden, device), group in cells.items():
        entry = {"variant": variant, "seeds": seeds, "threads": threads,
                 "hidden": [hidden, hidden], "device": device,
                 "steps_per_s": statistics.median(r["steps_per_s"] for r in group),
                 "repeats": [r["steps_per_s"] for r in group]}
        if variant == "vectorized":
            updates = statistics.median(r["updates_per_s"] for r in group)
            flops = seeds * update_flops(hidden)
            entry.update({"updates_per_s": updates, "update_gflops": updates * flops / 1e9,
                          "roofline_fraction": updates * flops / (peak[threads] * 1e9)})
        if variant != "separate":
            separate = cells.get(("separate", seeds, threads, hidden, device))
            if separate:
                entry["vs_separate"] = entry["steps_per_s"] / statistics.median(
                    r["steps_per_s"] for r in separate)
        table.append(entry)
    return {"benchmark": "train_throughput_seeds", "env": "HalfCheetah-v5",
            "agent": "conservative_bpql", "max_delay": MAX_DELAY, "batch_size": BATCH,
            "updates_per_step": 1, "warmup": args.warmup,
            "repeats": max(len(group) for group in cells.values()),
            "matmul_peak_gflops": peak, "torch": torch.__version__,
            "machine": platform.processor() or platform.machine(), "cores": os.cpu_count(),
            "rows": table}


def markdown(result: dict) -> str:
    device = result.get("device", "cpu")
    where = (f"{device}: {result['device_name']}" if result.get("device_name")
             else device.upper() if device == "cpu" else device)
    size = result.get("matmul_size", 1024)
    lines = [
        "# Many seeds in one process: aggregate steps/s (conservative-BPQL, HalfCheetah-v5, "
        f"Δmax 5, batch 256, 1 update/step, {where})", "",
        f"Median of {result['repeats']} repeat(s) (`python benchmarks/seed_throughput.py "
        f"--device {device}`). "
        "`vectorized`: one process, K seeds, stacked update; `separate`: K single-seed "
        f"processes at once on the same cores. Matrix-product peak (float32, {size}², "
        f"on {device}): " +
        ", ".join(f"{t} thread(s) {g:.0f} GFLOP/s"
                  for t, g in result["matmul_peak_gflops"].items()) + ".", "",
        "`vectorized, 1 process a core`: the seeds dealt among one single-thread process per "
        "core. Steps/s are aggregates over all seeds.", "",
        "| hidden | threads | seeds | separate steps/s | vectorized steps/s | ratio | "
        "vectorized, 1 process a core | ratio | stacked updates/s | update GFLOP/s | "
        "of roofline |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    by = {(r["variant"], r["seeds"], r["threads"], r["hidden"][0], r.get("device", "cpu")): r
          for r in result["rows"]}
    several = len({key[4] for key in by}) > 1  # rows of several devices: each row says which
    for (variant, seeds, threads, hidden, on), row in sorted(
            by.items(), key=lambda item: (item[0][4], -item[0][3], item[0][2], item[0][1])):
        if variant != "vectorized":
            continue
        separate = by.get(("separate", seeds, threads, hidden, on))
        separate_rate = f"{separate['steps_per_s']:.1f}" if separate else ""
        ratio = f"{row['vs_separate']:.2f}x" if "vs_separate" in row else ""
        per_core = by.get(("vectorized_per_core", seeds, threads, hidden, on))
        per_core_cells = (f"{per_core['steps_per_s']:.1f} | {per_core['vs_separate']:.2f}x"
                          if per_core and "vs_separate" in per_core else " | ")
        size = f"{hidden}x{hidden}" + (f" ({on})" if several else "")
        lines.append(
            f"| {size} | {threads} | {seeds} | {separate_rate} | "
            f"{row['steps_per_s']:.1f} | {ratio} | {per_core_cells} | "
            f"{row['updates_per_s']:.1f} | "
            f"{row['update_gflops']:.1f} | {100 * row['roofline_fraction']:.0f} % |")
    return "\n".join([*lines, ""])


if __name__ == "__main__":
    main()

"""The conservative agent across a live link: train in simulation, act over loopback UDP.

``python recipes/network_demo.py [--train] [--episodes 10] [--period 0.02] [--max-steps 200]``

1. ``--train``: trains conservative-BPQL and normal-BPQL on InvertedPendulum-v5 under uniform
   delays {0..5} ticks (the README's main job, ``experiment=quick``), seeds 0-2, into
   ``--runs`` (a finished run is skipped).
2. For every trained run: the return of ``--episodes`` deterministic episodes in simulation
   (the run's own delayed env), then across three processes on 127.0.0.1 in real time: the
   plant (``python -m torchrl_delay.network.plant``, ``--period`` s a tick), the delay proxy
   (``python -m torchrl_delay.network.proxy``, the run's delay process in ticks) and the agent
   (this process: :class:`~torchrl_delay.network.LinkEnv` and the policy). Episodes are capped
   at ``--max-steps`` on both sides.
3. The proxy alone with no configured delay: the latency it adds.

Writes ``--out``.json and .md (the tables BENCHMARKS.md includes) and ``--out``_latency.png
(the tick delays states were delivered with, against the configured distribution).
"""

from __future__ import annotations

import gc
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import torch

from torchrl_delay.checks import OneLineParser, report_user_errors
from torchrl_delay.network.agent import link_env_for, link_rule
from torchrl_delay.network.launch import LocalLink
from torchrl_delay.training.config import delay_process, validate
from torchrl_delay.training.evaluation import load_policy
from torchrl_delay.training.loop import evaluate

REPO = Path(__file__).resolve().parents[1]
TASK = "InvertedPendulum-v5"
AGENTS = ("conservative_bpql", "normal_bpql")


def train(runs: Path, seeds: list[int]) -> None:
    for algo in AGENTS:
        for seed in seeds:
            subprocess.run([sys.executable, str(REPO / "recipes" / "train.py"), f"algo={algo}",
                            f"seed={seed}", f"runs_root={runs}", "progress=false"], check=True)


def run_dirs(runs: Path, algo: str) -> list[Path]:
    return sorted(p.parent for p in (runs / algo).rglob("policy.pt")
                  if (p.parent / "summary.json").exists())


def delay_argument(delay: dict) -> str:
    return ",".join(f"{k}={v}" for k, v in delay.items() if k != "name")


class CollectorPauses:
    """The longest pass of Python's garbage collector while it is recording (ms)."""

    def __init__(self):
        self.longest, self.recording, self._began = 0.0, False, 0.0
        gc.callbacks.append(self._callback)

    def _callback(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._began = time.perf_counter()
        elif self.recording:
            self.longest = max(self.longest, 1000 * (time.perf_counter() - self._began))


PAUSES = CollectorPauses()


def live(run_dir: Path, episodes: int, period: float, max_steps: int, seed: int,
         work: Path, proxy_delay: dict | None = None) -> dict:
    """Sim and live returns of one trained run, with the link's counts and measurements.

    The proxy delays states with the run's own delay process, or ``proxy_delay``."""
    cfg, sim_env, policy = load_policy(run_dir)
    train = validate(cfg)
    algo = train.algo
    simulated = evaluate(sim_env, policy, episodes, seed, max_steps)
    delay = cfg["delay"] if proxy_delay is None else proxy_delay
    tag = f"{algo.name}_seed{train.seed}" + ("" if proxy_delay is None else "_proxy_only")
    record, plant_summary = work / f"{tag}_latencies.csv", work / f"{tag}_plant.json"
    proxy_summary = work / f"{tag}_proxy.json"
    record.unlink(missing_ok=True)
    budget = str(30 + episodes * max_steps * period * 3)
    plant = ["--env", train.env.id, "--clock", "realtime", "--period", period,
             "--seed", seed, "--max-episode-steps", max_steps, "--summary", plant_summary,
             "--max-seconds", budget]
    proxy = ["--period", period, "--seed", seed, "--record", record, "--summary", proxy_summary,
             "--max-seconds", budget]
    if delay.get("kind") != "none":
        proxy += ["--state-delay", delay_argument(delay)]
    with LocalLink([str(a) for a in plant], [str(a) for a in proxy]) as link:
        # a full garbage collection and gc.freeze() before each episode: no collector pass
        # inside one (LinkEnv's collect_garbage; this process is the demo's own)
        env = link_env_for(train, link.link, period=period, port=link.agent_port,
                           record_arrivals=True, collect_garbage=True)
        try:
            PAUSES.longest, PAUSES.recording = 0.0, True
            returns = evaluate(env, policy, episodes, seed, max_steps)
            PAUSES.recording = False
            accounts = env.base_env.accounts()
            reaction_ms = [1000 * t for t in env.base_env.reaction_times]
            arrivals = [a - g for _, _, g, a in env.base_env.arrivals]
        finally:
            env.close()
    rows = record.read_text().splitlines()[1:] if record.exists() else []
    header = record.read_text().splitlines()[0].split(",") if rows else []
    ticks = [int(r.split(",")[header.index("ticks")]) for r in rows]
    latency_ms = [float(r.split(",")[header.index("latency_ms")]) for r in rows]
    return {
        "run_dir": str(run_dir.relative_to(REPO)) if run_dir.is_relative_to(REPO) else str(
            run_dir), "algo": algo.name, "seed": train.seed, "delay": delay,
        "rule": link_rule(train)[0],
        "sim_returns": simulated, "live_returns": returns, "accounts": accounts,
        "longest_gc_pass_ms": PAUSES.longest,
        "reaction_ms": {"median": statistics.median(reaction_ms),
                        "p99": quantile(reaction_ms, 0.99), "max": max(reaction_ms)},
        "plant": json.loads(plant_summary.read_text()),
        "proxy": json.loads(proxy_summary.read_text()),
        "delivered_ticks": ticks, "agent_arrival_ticks": arrivals, "latency_ms": latency_ms,
    }


def quantile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, round(q * (len(ordered) - 1))))]


def summarise(results: list[dict], zero: dict, delay: dict, period: float) -> dict:
    by_algo: dict[str, dict] = {}
    for algo in AGENTS:
        rows = [r for r in results if r["algo"] == algo]
        if not rows:
            continue
        sim = [statistics.fmean(r["sim_returns"]) for r in rows]
        liv = [statistics.fmean(r["live_returns"]) for r in rows]
        spread = statistics.stdev(sim) if len(sim) > 1 else 0.0
        by_algo[algo] = {
            "seeds": [r["seed"] for r in rows], "sim_mean": statistics.fmean(sim),
            "sim_seed_std": spread, "live_mean": statistics.fmean(liv),
            "live_seed_std": statistics.stdev(liv) if len(liv) > 1 else 0.0,
            "within_sim_spread": abs(statistics.fmean(liv) - statistics.fmean(sim)) <= max(
                spread, 1e-9),
            "late": sum(r["accounts"]["late"] for r in rows),
            "lost": sum(r["accounts"]["late"] - r["accounts"]["late_arrivals"] for r in rows),
            "skipped": sum(r["accounts"]["skipped"] for r in rows),
            "used": sum(r["accounts"]["used"] for r in rows),
            "link_timeouts": sum(r["accounts"]["link_timeouts"] for r in rows),
            "late_actions": sum(r["accounts"]["late_actions"] for r in rows),
            "proxy_dropped": sum(r["proxy"]["states_dropped"] for r in rows),
        }
    lateness = [r["plant"]["lateness_p99_s"] for r in results]
    medians = [r["plant"]["lateness_median_s"] for r in results]
    ticks = [t for r in results for t in r["delivered_ticks"]]
    agent_ticks = [t for r in results for t in r["agent_arrival_ticks"]]
    pmf = delay_process(delay).pmf().tolist()
    measured = [ticks.count(d) / max(len(ticks), 1) for d in range(len(pmf))]
    seen = [agent_ticks.count(d) / max(len(agent_ticks), 1) for d in range(len(pmf))]
    return {
        "period_s": period, "delay": delay, "agents": by_algo,
        "tick_lateness_median_ms": 1000 * statistics.median(medians),
        "tick_lateness_p99_ms_worst_run": 1000 * max(lateness),
        "tick_lateness_p99_ms_median_run": 1000 * statistics.median(lateness),
        "agent_reaction_ms_median": statistics.median(r["reaction_ms"]["median"]
                                                      for r in results),
        "agent_reaction_ms_p99_worst_run": max(r["reaction_ms"]["p99"] for r in results),
        "configured_pmf": pmf, "measured_pmf": measured, "delivered": len(ticks),
        "agent_measured_pmf": seen, "agent_arrivals": len(agent_ticks),
        "beyond_max_delay": sum(t >= len(pmf) for t in ticks),
        "proxy_zero_delay_ms": {
            "median": statistics.median(zero["latency_ms"]),
            "p99": quantile(zero["latency_ms"], 0.99), "packets": len(zero["latency_ms"])},
    }


def markdown(summary: dict, results: list[dict], command: str, episodes: int, max_steps: int
             ) -> str:
    period_ms = 1000 * summary["period_s"]
    lines = [
        f"Conservative-BPQL and normal-BPQL trained in simulation (`experiment=quick`, "
        f"InvertedPendulum-v5, uniform delays {{0..5}} ticks), then run across plant + delay "
        f"proxy + agent, three processes on 127.0.0.1, in real time at a {period_ms:.0f} ms "
        f"control period. Returns: the mean of {episodes} deterministic episodes capped at "
        f"{max_steps} steps on both sides (so at most {max_steps}), per seed; ± is the std "
        f"over seeds. The plant was started with the evaluation seed, the simulated env "
        f"seeded per episode, so the episodes' initial states differ between the two. "
        f"Run: `{command}`.", "",
        "| agent | seeds | simulation | live link | live within sim's seed spread | late "
        "| lost | used | link timeouts |", "|---|---|---:|---:|---|---:|---:|---:|---:|"]
    for algo, row in summary["agents"].items():
        lines.append(
            f"| {algo} | {','.join(map(str, row['seeds']))} | {row['sim_mean']:.1f} ± "
            f"{row['sim_seed_std']:.1f} | {row['live_mean']:.1f} ± {row['live_seed_std']:.1f} "
            f"| {'yes' if row['within_sim_spread'] else 'no'} | {row['late']} | {row['lost']} "
            f"| {row['used']} | {row['link_timeouts']} |")
    lines += [
        "", f"- Tick lateness of the plant (how late a tick started against its schedule): "
        f"median {summary['tick_lateness_median_ms']:.3f} ms, 99th percentile "
        f"{summary['tick_lateness_p99_ms_median_run']:.3f} ms (median run), "
        f"{summary['tick_lateness_p99_ms_worst_run']:.3f} ms (worst run), against the target "
        f"of a tenth of the period, {period_ms / 10:.1f} ms.",
        f"- The agent's reaction (from handing out a tick's view to the action chosen on it: "
        f"the policy and TorchRL's step loop): median {summary['agent_reaction_ms_median']:.3f}"
        f" ms, 99th percentile {summary['agent_reaction_ms_p99_worst_run']:.3f} ms (worst "
        f"run), of the {period_ms:.0f} ms period.",
        f"- The proxy's own latency with no configured delay (plant send to proxy release): "
        f"median {summary['proxy_zero_delay_ms']['median']:.3f} ms, 99th percentile "
        f"{summary['proxy_zero_delay_ms']['p99']:.3f} ms over "
        f"{summary['proxy_zero_delay_ms']['packets']} states.",
        "- Tick delays the proxy delivered the states with, against the configured "
        "distribution (![latency histogram](network_link_latency.png)): "
        + ", ".join(f"{d}: {m:.3f} (configured {c:.3f})" for d, (m, c) in enumerate(
            zip(summary["measured_pmf"], summary["configured_pmf"], strict=True)))
        + f", over {summary['delivered']} delivered states ({summary['beyond_max_delay']} "
        "beyond Δmax). The agent's own measurement (arrival tick - generation tick of the "
        f"{summary['agent_arrivals']} states it stored): "
        + ", ".join(f"{d}: {m:.3f}" for d, m in enumerate(summary["agent_measured_pmf"])) + ".",
        "", "Per run (episode returns):", ""]
    for r in results:
        lines.append(f"- {r['algo']} seed {r['seed']}: simulation "
                     f"{statistics.fmean(r['sim_returns']):.1f}, live "
                     f"{statistics.fmean(r['live_returns']):.1f} "
                     f"(min {min(r['live_returns']):.0f}); plant tick lateness p99 "
                     f"{1000 * r['plant']['lateness_p99_s']:.3f} ms; link timeouts "
                     f"{r['accounts']['link_timeouts']}, late actions "
                     f"{r['accounts']['late_actions']}; the agent's longest garbage-collector "
                     f"pass {r['longest_gc_pass_ms']:.1f} ms (resets included: the full "
                     "collection LinkEnv makes before each episode)")
    return "\n".join(lines) + "\n"


def plot(summary: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    delays = range(len(summary["configured_pmf"]))
    figure, axis = plt.subplots(figsize=(5, 3))
    axis.bar([d - 0.2 for d in delays], summary["configured_pmf"], width=0.4, label="configured")
    axis.bar([d + 0.2 for d in delays], summary["measured_pmf"], width=0.4, label="measured")
    axis.set_xlabel("delay (ticks)")
    axis.set_ylabel("fraction of states")
    axis.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def main(argv: list[str] | None = None) -> dict:
    parser = OneLineParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, default=REPO / "benchmarks" / "runs" / "network_demo",
                        help="where the trained runs are (or go, with --train)")
    parser.add_argument("--train", action="store_true", help="train the agents first")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="run seeds")
    parser.add_argument("--episodes", type=int, default=10, help="live episodes a run")
    parser.add_argument("--period", type=float, default=0.02, help="control period in s")
    parser.add_argument("--max-steps", type=int, default=200, help="steps an episode")
    parser.add_argument("--seed", type=int, default=12345, help="evaluation seed")
    parser.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" /
                        "network_link", help="the results' path, without a suffix")
    args = parser.parse_args(argv)
    for flag, value, ok, allowed in (
            ("--episodes", args.episodes, args.episodes >= 1, "an integer >= 1"),
            ("--period", args.period, args.period > 0, "seconds > 0"),
            ("--max-steps", args.max_steps, args.max_steps >= 1, "an integer >= 1"),
            ("--seeds", args.seeds, min(args.seeds) >= 0, "integers >= 0"),
            ("--seed", args.seed, args.seed >= 0, "an integer >= 0")):
        if not ok:
            parser.error(f"{flag}: got {value!r}; allowed: {allowed}")
    torch.set_num_threads(1)
    if args.train:
        with report_user_errors():
            train(args.runs, args.seeds)
    found = {algo: [d for d in run_dirs(args.runs, algo)
                    if int(d.name.removeprefix("seed")) in args.seeds] for algo in AGENTS}
    for algo, dirs in found.items():
        if not dirs:
            parser.error(f"--runs: no finished {algo} run under {args.runs}; pass --train")
    work = args.out.parent / (args.out.name + "_runs")
    try:
        work.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        parser.error(f"--out: cannot create {work} ({error.strerror or error})")
    results = []
    for algo in AGENTS:
        dirs = found[algo]
        for run_dir in dirs:
            results.append(live(run_dir, args.episodes, args.period, args.max_steps,
                                args.seed, work))
            print(json.dumps({k: results[-1][k] for k in ("algo", "seed", "sim_returns",
                                                          "live_returns")}), flush=True)
    zero = live(dirs[0], 2, args.period, args.max_steps, args.seed, work,
                proxy_delay={"kind": "none"})
    summary = summarise(results, zero, results[0]["delay"], args.period)
    command = "python recipes/network_demo.py" + (" --train" if args.train else "")
    raw = ("delivered_ticks", "agent_arrival_ticks", "latency_ms")  # the histograms hold them
    args.out.with_suffix(".json").write_text(json.dumps(
        {"summary": summary, "runs": [{k: v for k, v in r.items() if k not in raw}
                                      for r in results]}, indent=1))
    args.out.with_suffix(".md").write_text(markdown(summary, results, command, args.episodes,
                                                        args.max_steps))
    plot(summary, args.out.parent / (args.out.name + "_latency.png"))
    print(json.dumps(summary, indent=2))
    return summary


if __name__ == "__main__":
    main()

"""Writes BENCHMARKS.md and its plots from the committed result files, and nothing else.

``python benchmarks/learning/report.py [--suite cpu_scale]``

Reads ``benchmarks/results/learning/<suite>/runs/**.json`` (finished runs only, see
``store.py``), writes ``benchmarks/results/learning/<suite>/tables.json`` (every number
of the report), PNG plots next to it, and ``BENCHMARKS.md`` at the repository's root. The
speed benchmarks' Markdown tables (``benchmarks/results/*.md``) are included as they are.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from dataclasses import dataclass
from pathlib import Path

from aggregate import Cell, cells_of, evaluation_returns, identical_curves, normalized_score
from sample_efficiency import rerun_section, sample_efficiency_section
from store import REPO, RESULTS, load_results, result_path

#: The paper's Table 1 and Table 2 (1M steps, 5 seeds, -v3/-v2 tasks), for reference only:
#: (env, Δmax) -> algo -> (final return, normalized score or None).
PAPER = {
    ("HalfCheetah-v5", 5): {"random": (-285.01, None), "sac": (8608.4, None),
                            "normal_sac": (-279.5, None), "conservative_bpql": (5583.9, 0.68),
                            "bpql": (5212.7, 0.62), "delayed_sac": (4569.4, None),
                            "state_augmentation_mlp": (2442.1, None)},
    ("InvertedPendulum-v5", 5): {"random": (5.6, None), "sac": (964.3, None),
                                 "normal_sac": (32.2, None),
                                 "conservative_bpql": (958.8, 0.99), "bpql": (955.9, 1.00),
                                 "delayed_sac": (964.2, None),
                                 "state_augmentation_mlp": (283.1, None)},
    ("InvertedPendulum-v5", 10): {"normal_sac": (31.3, None), "conservative_bpql": (936.9, 0.98),
                                  "bpql": (934.7, 0.97), "delayed_sac": (947.6, None),
                                  "state_augmentation_mlp": (58.7, None)},
    ("InvertedPendulum-v5", 20): {"normal_sac": (24.3, None), "conservative_bpql": (566.9, 0.58),
                                  "bpql": (608.7, 0.58), "delayed_sac": (933.5, None),
                                  "state_augmentation_mlp": (24.3, None)},
}
#: our agents whose paper figure is another name's: the paper does not say which view its
#: delayed-SAC used, so its figure is quoted against both
PAPER_NAME = {"delayed_sac_normal": "delayed_sac", "delayed_sac_conservative": "delayed_sac"}
#: seeds per cell in the suite (the paper's protocol has 5)
SEEDS = 3
LABELS = {
    "random": "random policy", "sac": "delay-free SAC", "normal_sac": "normal SAC",
    "conservative_sac": "conservative-SAC", "conservative_bpql": "conservative-BPQL (random)",
    "bpql": "BPQL (constant Δmax)", "freeze_bpql": "freeze (BPQL learner)",
    "delayed_sac_normal": "delayed-SAC (normal view)",
    "delayed_sac_conservative": "delayed-SAC (conservative view)",
    "state_augmentation_mlp": "state augmentation-MLP", "normal_bpql": "normal-BPQL",
}
DELAYED = ("conservative_bpql", "bpql", "conservative_sac", "normal_sac")
#: issue 6's agents, rows of the Δmax = 5 tables
OTHERS = ("freeze_bpql", "delayed_sac_normal", "delayed_sac_conservative",
          "state_augmentation_mlp")
FIG3_RATES = (1.0, 3.0, 5.0, 7.0, 9.0)
QUANTILES = (0.9, 0.95, 0.99)
LOGNORMAL = "lognormal1.0-0.75-cap30"


@dataclass(frozen=True)
class Block:
    """One table: an env at a step budget, delayed agents under one delay config."""

    title: str
    slug: str
    env: str
    frames: int
    max_delay: int
    delay: str  # delay config name of the delayed agents' runs
    algos: tuple[str, ...] = DELAYED
    commands: tuple[str, ...] = ()  # the Hydra multiruns that produce the table


MULTIRUN = "python recipes/train.py -m hydra/launcher=local experiment="
BLOCKS = [
    Block("Table 1 at CPU scale: HalfCheetah-v5, uniform delays {1..5}, 100k steps",
          "table1_half_cheetah", "HalfCheetah-v5", 100_000, 5, "uniform1-5", DELAYED + OTHERS,
          (f"{MULTIRUN}bench_table1_half_cheetah", f"{MULTIRUN}bench_reference_half_cheetah",
           f"{MULTIRUN}bench_other_agents_half_cheetah")),
    *[Block(f"Table 1 at CPU scale: InvertedPendulum-v5, uniform delays {{1..{d}}}, 30k steps",
            f"table1_inverted_pendulum_d{d}", "InvertedPendulum-v5", 30_000, d, f"uniform1-{d}",
            DELAYED + (OTHERS if d == 5 else ()),
            (f"{MULTIRUN}bench_table1_inverted_pendulum delay.high={d}",
             f"{MULTIRUN}bench_reference_inverted_pendulum",
             *([f"{MULTIRUN}bench_other_agents_inverted_pendulum"] if d == 5 else [])))
      for d in (5, 10, 20)],
]


def _fmt(value: float | None, digits: int = 1) -> str:
    return "–" if value is None or math.isnan(value) else f"{value:.{digits}f}"


def _pm(stats: tuple[float, float] | None, seeds: int = 2) -> str:
    """mean ± std; a single seed has no spread to show."""
    if stats is None:
        return "–"
    return f"{stats[0]:.1f}" if seeds == 1 else f"{stats[0]:.1f} ± {stats[1]:.1f}"


def block_rows(block: Block, cells: dict) -> list[dict]:
    """The rows of one table, with the normalized scores where both references exist.

    ``normalized`` is the paper's score on final returns; ``normalized_auc`` applies the
    same formula to the AUCs, so it also counts how fast each agent got there.
    """
    random = cells.get((block.env, "random", "none", block.frames))
    delay_free = cells.get((block.env, "sac", "none", block.frames))
    rows = []
    for algo, delay in [("random", "none"), ("sac", "none"),
                        *[(a, block.delay) for a in block.algos]]:
        cell: Cell | None = cells.get((block.env, algo, delay, block.frames))
        paper = PAPER.get((block.env, block.max_delay), {}).get(PAPER_NAME.get(algo, algo),
                                                                  (None, None))
        row = {"algo": algo, "delay": delay, "seeds": [] if cell is None else cell.seeds,
               "final": None if cell is None else cell.final(),
               "auc": None if cell is None else cell.auc(), "normalized": None,
               "normalized_auc": None, "paper_final": paper[0], "paper_normalized": paper[1]}
        if cell is not None and random is not None and delay_free is not None:
            row["normalized"] = normalized_score(cell.final()[0], delay_free.final()[0],
                                                 random.final()[0])
            row["normalized_auc"] = normalized_score(cell.auc()[0], delay_free.auc()[0],
                                                     random.auc()[0])
        rows.append(row)
    return rows


def block_markdown(block: Block, rows: list[dict], cells: dict) -> list[str]:
    lines = [f"### {block.title}", "",
             f"![learning curves](benchmarks/results/learning/cpu_scale/plots/{block.slug}.png)",
             "", "| agent | delay | seeds | final return | AUC (time-average return) | "
             "normalized | normalized AUC | paper final (1M) | paper normalized (1M) |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|"]
    for row in rows:
        seeds = ",".join(map(str, row["seeds"])) or "none yet"
        lines.append(
            f"| {LABELS.get(row['algo'], row['algo'])} | {row['delay']} | {seeds} | "
            f"{_pm(row['final'], len(row['seeds']))} | {_pm(row['auc'], len(row['seeds']))} | "
            f"{_fmt(row['normalized'], 2)} | {_fmt(row['normalized_auc'], 2)} | "
            f"{_fmt(row['paper_final'])} | {_fmt(row['paper_normalized'], 2)} |")
    lines += ["", *verdicts(block, rows, cells), "", "Reproduce (each is a Hydra multirun; "
              "`benchmarks/learning/sweep.py` runs them all as one queue):", "", "```bash",
              *block.commands, "```", ""]
    return lines


def verdicts(block: Block, rows: list[dict], cells: dict) -> list[str]:
    """What the table says about the paper's claims, from its numbers."""
    by_algo = {row["algo"]: row for row in rows}
    out = []
    conservative = cells.get((block.env, "conservative_bpql", block.delay, block.frames))
    constant = cells.get((block.env, "bpql", block.delay, block.frames))
    if conservative is not None and constant is not None:
        out.append(proposition_3_1_verdict(conservative, constant))
    normal = by_algo.get("normal_sac")
    cbpql = by_algo.get("conservative_bpql")
    def shown(row):
        return _pm(row["final"], len(row["seeds"]))

    def enough(*rows):
        return all(row and len(row["seeds"]) >= 2 for row in rows)

    if normal and cbpql and normal["final"] and cbpql["final"]:
        def claim(measure: str) -> str:
            gap = cbpql[measure][0] - normal[measure][0]
            spread = cbpql[measure][1] + normal[measure][1]
            verdict = ("needs two seeds of each before a verdict" if not enough(normal, cbpql)
                       else "holds" if gap > 2 * spread else "is not shown at this budget")
            return (f"the claim {verdict} (gap {gap:.1f} against twice the summed seed std, "
                    f"{2 * spread:.1f})")

        seeds = len(cbpql["seeds"]), len(normal["seeds"])
        out.append(
            f"- **Conservative ≫ normal**: conservative-BPQL {shown(cbpql)} against "
            f"normal SAC {shown(normal)} on final return: {claim('final')}; on AUC (the whole "
            f"curve, less at the mercy of one evaluation) {_pm(cbpql['auc'], seeds[0])} "
            f"against {_pm(normal['auc'], seeds[1])}: {claim('auc')}.")
    csac = by_algo.get("conservative_sac")
    if csac and cbpql and csac["final"] and cbpql["final"]:
        caveat = "" if enough(csac, cbpql) else " (fewer than two seeds each so far)"
        out.append(
            f"- **BPQL's beta critic against conservative-SAC** (Figure 4): final return "
            f"{shown(cbpql)} against {shown(csac)}, AUC {_pm(cbpql['auc'], len(cbpql['seeds']))}"
            f" against {_pm(csac['auc'], len(csac['seeds']))} (the AUC measures sample "
            f"efficiency, the paper's point){caveat}.")
    if cbpql and cbpql["normalized"] is not None and cbpql["paper_normalized"] is not None:
        out.append(
            f"- **Delay-free normalized score**: conservative-BPQL {cbpql['normalized']:.2f} on "
            f"final returns and {cbpql['normalized_auc']:.2f} on AUCs here, against the "
            f"paper's {cbpql['paper_normalized']:.2f} at 1M steps: a {block.frames // 1000}k-step "
            "score, where the delay-free agent is early in its learning too; the AUC score "
            "weighs the whole curve, so it also counts how much later the delayed agent "
            "learned" + (", and above 1 its curve lay above the delay-free agent's on "
                         "average: at this budget it learned sooner, which the paper does "
                         "not report" if cbpql["normalized_auc"] > 1 else "")
            + ("" if enough(cbpql, by_algo["sac"]) else " (fewer than two seeds each so far)")
            + ".")
    if conservative is not None:
        out += warmup_verdict(conservative, block)
    out += other_agents_verdicts(rows, cells, block)
    missing = [LABELS.get(r["algo"], r["algo"]) for r in rows if not r["seeds"]]
    if missing:
        out.append(f"- Missing cells (queued, not run yet; see *Runs not done yet*): "
                   f"{', '.join(missing)}.")
    short = [f"{LABELS.get(r['algo'], r['algo'])} ({len(r['seeds'])})" for r in rows
             if 0 < len(r["seeds"]) < SEEDS]
    if short:
        out.append(f"- Cells with fewer than {SEEDS} seeds so far (seeds done): "
                   f"{', '.join(short)}.")
    return out


def written_fraction(cell: Cell) -> float | None:
    """The mean fraction of a cell's steps written to replay (the rest are each episode's
    first Δ steps, before x_t exists); None where its runs kept no replay counts."""
    runs = [r["summary"] for r in cell.runs if "replay" in r["summary"]]
    if not runs:
        return None
    return statistics.fmean(1 - s["replay"]["excluded"] / s["frames"] for s in runs)


#: episode lengths under the zero action (benchmarks/noop_episodes.py, committed)
NOOP_EPISODES = REPO / "benchmarks" / "results" / "noop_episodes.json"


def noop_episode_lengths(env_id: str, path: Path = NOOP_EPISODES) -> list[int]:
    """How long an episode of ``env_id`` lasts under the zero action (what the delay warm-up's
    no-ops leave the agent), from the committed measurement."""
    measured = json.loads(Path(path).read_text())
    if env_id not in measured:
        raise KeyError(f"{path} has no {env_id}: run python benchmarks/noop_episodes.py "
                       f"{env_id}")
    return measured[env_id]


def warmup_verdict(conservative: Cell, block: Block) -> list[str]:
    """Flags a table where most of conservative-BPQL's steps fell in the delay warm-up."""
    written = written_fraction(conservative)
    if written is None or written >= 0.5:
        return []
    lengths = noop_episode_lengths(block.env)
    within = sum(n <= block.max_delay for n in lengths) / len(lengths)
    return [f"- **The delay warm-up ate most episodes**: only {written:.0%} of conservative-"
            f"BPQL's steps reached replay. Each episode's first Δmax = {block.max_delay} steps "
            f"are no-ops, before x_t exists, and an episode of {block.env} under no-ops lasts a "
            f"median of {statistics.median(lengths):g} steps ({min(lengths)} to "
            f"{max(lengths)}; {within:.0%} end within {block.max_delay}; {len(lengths)} "
            "seeds), so most episodes end before the agent acts or soon after, whatever it "
            "learned: the returns say more about the warm-up than about the agents. The "
            "paper names the warm-up (Section 4, computational overheads) but not what its "
            "agents do during it."]


def proposition_3_1_verdict(conservative: Cell, constant: Cell) -> str:
    """Conservative-BPQL (random delays) against BPQL (constant Δmax), seed by seed; a pair
    that is not identical is named, with whether its two runs shared a machine."""
    shared, same = identical_curves(conservative, constant)
    simulated = simulated_seeds(conservative)
    text = (f"- **Proposition 3.1 in practice** (conservative-BPQL under random delays ≈ BPQL "
            f"under constant Δmax): the evaluation returns are identical, episode for episode, "
            f"in {same} of {shared} shared seeds ({arrivals_note(simulated)}). Same seed, "
            "same networks, same draws: the "
            "conservative agent's inputs do not depend on the delays, so the two runs are the "
            "same computation")
    if same == shared:
        return text + ", and the paper's *nearly identical* is *identical* here."
    a, b = conservative.by_seed(), constant.by_seed()
    differ = []
    for seed in sorted(set(a) & set(b)):
        if evaluation_returns(a[seed]) == evaluation_returns(b[seed]):
            continue
        finals = [r[seed]["summary"]["final_eval_return"] for r in (a, b)]
        differ.append(f"seed {seed} ({provenance(a[seed], b[seed])}; final {finals[0]:.1f}"
                      f" against {finals[1]:.1f})")
    return (text + " only where every floating-point operation rounds the same way, which two "
            "CPUs need not do, and training amplifies the first difference; not identical: "
            + ", ".join(differ) + ".")


def simulated_seeds(cell: Cell) -> list[int]:
    """The seeds whose runs simulated and checked every arrival (``check_arrivals``)."""
    return sorted(r["summary"]["seed"] for r in cell.runs
                  if r["summary"].get("arrivals_simulated"))


def arrivals_note(simulated: list[int]) -> str:
    """Which of a conservative cell's seeds simulated and checked their arrivals."""
    if not simulated:
        return ("no run here simulated its arrivals: the transform skipped the delay draws, "
                "which no output can depend on")
    seeds = "seed" + "s" * (len(simulated) > 1) + " " + ", ".join(map(str, simulated))
    return (f"arrivals simulated and checked in {seeds}; the other runs skipped the delay "
            "draws, which no output can depend on")


def against_paper(row: dict) -> str | None:
    """Where an agent's final return lies against the paper's, at two seed stds."""
    if row["final"] is None or row["paper_final"] is None:
        return None
    mean, std = row["final"]
    relation = ("above" if mean - 2 * std > row["paper_final"] else
                "below" if mean + 2 * std < row["paper_final"] else "within two seed stds of")
    return f"{relation} the paper's {row['paper_final']:.1f} at 1M steps"


def other_agents_verdicts(rows: list[dict], cells: dict, block: Block) -> list[str]:
    """Issue 6's agents: each against the paper, freeze's time frozen, the two views."""
    by_algo = {row["algo"]: row for row in rows}
    out = []
    for algo in OTHERS:
        row = by_algo.get(algo)
        if row is None or not row["seeds"]:
            continue
        text = (f"- **{LABELS[algo]}**: final return {_pm(row['final'], len(row['seeds']))}, "
                f"AUC {_pm(row['auc'], len(row['seeds']))}")
        relation = against_paper(row)
        if relation is not None:
            text += f"; {relation}"
            if algo in PAPER_NAME:
                text += " (the paper does not say which view its delayed-SAC used)"
        if algo == "freeze_bpql":
            cell = cells[(block.env, algo, block.delay, block.frames)]
            fractions = [r["summary"]["frozen_steps"] / r["summary"]["frames"]
                         for r in cell.runs]
            text += (f"; frozen (no-op) for {statistics.mean(fractions):.0%} of its steps on "
                     "average, which replay excludes")
        out.append(text + ".")
    cbpql = by_algo.get("conservative_bpql")
    compared = []
    for algo in OTHERS:
        row = by_algo.get(algo)
        if cbpql is None or row is None or len(row["seeds"]) < 2 or len(cbpql["seeds"]) < 2:
            continue
        compared.append(f"{_relation(cbpql['auc'], row['auc'])} {LABELS[algo]}'s "
                        f"{row['auc'][0]:.1f}")
    if compared:
        out.append(f"- **Conservative-BPQL against the other agents** (the paper: the best on "
                   f"every task), on AUC at two summed seed stds: "
                   f"{_pm(cbpql['auc'], len(cbpql['seeds']))}, {'; '.join(compared)}.")
    if by_algo.get("state_augmentation_mlp", {}).get("paper_final") is not None:
        row = by_algo["state_augmentation_mlp"]
        if row["seeds"] and against_paper(row).startswith("above"):
            out.append("- **State augmentation-MLP disagrees with the paper**: ours is above "
                       f"the paper's figure, at {block.frames // 1000}k steps against "
                       "its 1M. Its critic is Wang et al.'s delay-reconciled Q(s_t, a_t) on "
                       "the true state, used in training only; our actor's input adds a mask "
                       "and the state's age, and their auxiliary losses are left out (see "
                       "`configs/algo/state_augmentation_mlp.yaml`). The paper does not give "
                       "its variant's settings, so we cannot say which difference accounts "
                       "for the gap.")
    return out


def _plot(path: Path, draw) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(6.4, 4.0))
    draw(axis)
    if axis.lines:
        axis.legend(fontsize=7)
    else:
        axis.text(0.5, 0.5, "no finished runs yet", ha="center", transform=axis.transAxes)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=100)
    plt.close(figure)


def plot_block(block: Block, cells: dict, path: Path) -> None:
    """The block's learning curves: mean ± std over seeds of the evaluation return."""

    def draw(axis) -> None:
        for algo, delay in [("random", "none"), ("sac", "none"),
                            *[(a, block.delay) for a in block.algos]]:
            cell = cells.get((block.env, algo, delay, block.frames))
            if cell is None:
                continue
            frames, mean, std = cell.curve()
            # BPQL dashed: under Proposition 3.1 it lies exactly on conservative-BPQL
            axis.plot(frames, mean, label=f"{LABELS.get(algo, algo)} (n={len(cell.runs)})",
                      linestyle="--" if algo == "bpql" else "-")
            axis.fill_between(frames, [m - s for m, s in zip(mean, std, strict=True)],
                              [m + s for m, s in zip(mean, std, strict=True)], alpha=0.2)
        axis.set_xlabel("environment steps")
        axis.set_ylabel("evaluation return")
        axis.set_title(block.title, fontsize=9)

    _plot(path, draw)


def fig3_section(cells: dict, plots: Path) -> tuple[list[str], dict]:
    """Figure 3: each agent's final return under Poisson(μ) delays, over its own μ = 1."""
    from torchrl_delay.delays import TruncatedPoissonDelay

    env, frames, agents = "InvertedPendulum-v5", 30_000, ("conservative_bpql", "normal_bpql")
    lines = [
        "### Figure 3 at CPU scale: invariance in μ (InvertedPendulum-v5, Poisson(μ) "
        "truncated to {0..10}, 30k steps)", "",
        "![normalized return against μ](benchmarks/results/learning/cpu_scale/plots/fig3.png)",
        "",
        "The normal agent is **normal-BPQL**: BPQL's learner (actor on x_t, beta critic on "
        "s_t) with the normal agent's usage rule (Definition 1: states in generation order, "
        "one new state a step) and its variable-length x_t padded to Δmax with the age. Only "
        "the usage rule differs from conservative-BPQL, which is what Figure 3 is about; "
        "the memoryless normal SAC of Table 1 stays near the random policy at these "
        "budgets, and a ratio of two near-random returns says nothing. Expect the normal "
        "agent's age to ratchet up to the largest delay seen so far in the episode (it never "
        "decreases, see README's findings): with small μ that stays well below 10, with "
        "large μ it reaches 10 soon, where it uses what the conservative agent uses. The "
        "paper ran "
        "Figure 3 on HalfCheetah at 1M steps; this is InvertedPendulum at 30k.", "",
        "| μ | E_λ[Δ] (truncated) | conservative-BPQL final | normalized | normal-BPQL final "
        "| normalized |", "|---:|---:|---:|---:|---:|---:|"]
    numbers: dict = {}
    base = {a: cells.get((env, a, "poisson1.0-max10", frames)) for a in agents}
    for rate in FIG3_RATES:
        mean_delay = TruncatedPoissonDelay(rate, 10).mean
        row: dict = {"rate": rate, "truncated_mean": mean_delay}
        parts = [f"{rate:g}", f"{mean_delay:.2f}"]
        for agent in agents:
            cell = cells.get((env, agent, f"poisson{rate}-max10", frames))
            ratio = None
            if cell is not None and base[agent] is not None and base[agent].final()[0]:
                ratio = cell.final()[0] / base[agent].final()[0]
            row[agent] = {"final": None if cell is None else cell.final(), "normalized": ratio,
                          "seeds": [] if cell is None else cell.seeds}
            parts += [_pm(row[agent]["final"], len(row[agent]["seeds"])), _fmt(ratio, 2)]
        numbers[str(rate)] = row
        lines.append("| " + " | ".join(parts) + " |")

    def draw(axis):
        for agent in agents:
            points = [(numbers[str(r)]["rate"], numbers[str(r)][agent]["normalized"])
                      for r in FIG3_RATES if numbers[str(r)][agent]["normalized"] is not None]
            if points:
                axis.plot(*zip(*points, strict=True), marker="o", label=LABELS[agent])
        axis.set_xlabel("Poisson rate μ (Δmax = 10)")
        axis.set_ylabel("final return / final return at μ = 1")

    _plot(plots / "fig3.png", draw)
    lines += ["", "```bash", f"{MULTIRUN}bench_fig3_inverted_pendulum", "```"]
    lines += ["", *fig3_verdicts(cells, numbers)]
    return [*lines, ""], numbers


def _relation(a: tuple[float, float], b: tuple[float, float]) -> str:
    """a against b at twice their summed seed std: above, below or not distinguishable."""
    gap, spread = a[0] - b[0], 2 * (a[1] + b[1])
    return "above" if gap > spread else "below" if -gap > spread else "not distinguishable from"


def fig3_verdicts(cells: dict, numbers: dict) -> list[str]:
    """Figure 3's claims: conservative-BPQL is invariant in μ (here exactly: with Δmax fixed,
    its runs at one seed are one computation, the same as Table 1's at Δmax 10), and the
    normal agent deteriorates as μ grows."""
    env, frames = "InvertedPendulum-v5", 30_000
    runs = {rate: cells.get((env, "conservative_bpql", f"poisson{rate}-max10", frames))
            for rate in FIG3_RATES}
    table1 = cells.get((env, "conservative_bpql", "uniform1-10", frames))
    compared, differ = 0, []
    first = runs[FIG3_RATES[0]]
    for seed, record in ({} if first is None else first.by_seed()).items():
        others = [(f"μ = {rate:g}", runs[rate].by_seed().get(seed)) for rate in FIG3_RATES[1:]
                  if runs[rate] is not None]
        if table1 is not None:
            others.append(("Table 1's uniform {1..10}", table1.by_seed().get(seed)))
        for name, other in others:
            if other is None:
                continue
            compared += 1
            if evaluation_returns(other) != evaluation_returns(record):
                differ.append(f"seed {seed}, {name} ({provenance(record, other)})")
    out = []
    if compared:
        out.append(
            f"- **Invariance in μ, run by run**: with Δmax fixed the conservative agent's "
            "inputs do not depend on the delays (Proposition 3.1), so at one seed its runs at "
            "every μ, and Table 1's at uniform delays {1..10}, are one computation: "
            f"{compared - len(differ)} of {compared} runs have the same evaluation returns, "
            "episode for episode, as the same seed at μ = 1"
            + ("." if not differ else "; not identical: " + ", ".join(differ)
               + " (another CPU or code version need not round every operation the same way, "
               "and training amplifies the first difference)."))
    ratios = [numbers[str(r)]["conservative_bpql"]["normalized"] for r in FIG3_RATES]
    seed_sets = {tuple(numbers[str(r)][a]["seeds"]) for r in FIG3_RATES
                 for a in ("conservative_bpql", "normal_bpql")}
    if None in ratios or len(seed_sets) > 1:
        return [*out, "- Not all μ are done yet with the same seeds for both agents; no "
                      "verdict on the normalized returns (a ratio of means over different "
                      "seeds would measure the seeds)."]
    out.append(f"- **Invariance in μ**: conservative-BPQL's normalized return spans "
               f"{max(ratios) - min(ratios):.2f} over μ = 1..9 (the paper: flat).")
    normal = {r: numbers[str(r)]["normal_bpql"] for r in FIG3_RATES}
    if len(next(iter(seed_sets))) < 2:
        return [*out, "- The normal agent needs two seeds at every μ before a verdict."]
    base = normal[FIG3_RATES[0]]["final"]
    against = [(r, _relation(normal[r]["final"], base)) for r in FIG3_RATES[1:]]
    falls = [r for r, rel in against if rel == "below"]
    rises = [r for r, rel in against if rel == "above"]
    verdict = ("supports it" if falls and not rises else
               "contradicts it" if rises and not falls else
               "is mixed" if falls else "does not show it at this budget")
    out.append(
        "- **The normal agent deteriorates as μ grows** (the paper's Figure 3): normal-BPQL's "
        "final return at each μ against its μ = 1 return, at twice the summed seed std: "
        + "; ".join(f"μ = {r:g} {rel} it" for r, rel in against) + f". Ours {verdict}.")
    conservative = {r: numbers[str(r)]["conservative_bpql"]["final"] for r in FIG3_RATES}
    out.append(
        "- **Normal against conservative, absolute**: Theorem 3.3's 0 ≤ J_meta − J*_max says "
        "the meta-policy (the optimal constant-delay policy for each realized delay) does at "
        "least as well as the optimal conservative one, the gap closing as E_λ[Δ] → Δmax; "
        "learned agents need not. Normal-BPQL's final return against "
        "conservative-BPQL's: " + "; ".join(
            f"μ = {r:g} {_relation(normal[r]['final'], conservative[r])} it"
            for r in FIG3_RATES) + ".")
    return out


def quantile_section(cells: dict) -> tuple[list[str], dict]:
    """Appendix A.2: pseudo-maxima at quantiles of a long-tailed delay against the cap."""
    from torchrl_delay.delays import LogNormalDelay

    env, frames = "InvertedPendulum-v5", 30_000
    process = LogNormalDelay(1.0, 0.75, 30)
    lines = ["### Quantile cut-off (Appendix A.2): log-normal delays (μ 1.0, σ 0.75, cap 30), "
             "InvertedPendulum-v5, 30k steps", "",
             "| agent Δ | seeds | final return | AUC | late states reused (fraction of "
             "decisions) | steps written to replay (fraction) |", "|---|---|---:|---:|---:|---:|"]
    numbers = {}
    variants = [("cap (true maximum)", "conservative_bpql", process.max_delay)]
    variants += [(f"{q:g} quantile", f"conservative_bpql_q{q}", process.quantile(q))
                 for q in QUANTILES]
    for label, algo, delta in variants:
        cell = cells.get((env, algo, LOGNORMAL, frames))
        late = written = None
        if cell is not None:
            fractions, written_fractions = [], []
            for run in cell.runs:
                summary = run["summary"]
                decisions = summary["frames"] - summary["replay"]["excluded"]
                fractions.append(summary.get("late_states", 0) / max(decisions, 1))
                written_fractions.append(decisions / summary["frames"])
            late, written = statistics.fmean(fractions), statistics.fmean(written_fractions)
        numbers[algo] = {"delta": delta, "final": None if cell is None else cell.final(),
                         "auc": None if cell is None else cell.auc(), "late_fraction": late,
                         "written_fraction": written,
                         "seeds": [] if cell is None else cell.seeds}
        seeds = ",".join(map(str, numbers[algo]["seeds"])) or "none yet"
        n = len(numbers[algo]["seeds"])
        lines.append(f"| {label}: Δ = {delta} | {seeds} | {_pm(numbers[algo]['final'], n)} | "
                     f"{_pm(numbers[algo]['auc'], n)} | {_fmt(late, 3)} | "
                     f"{_fmt(written, 3)} |")
    lines += quantile_verdicts(numbers)
    lines += ["", "```bash", f"{MULTIRUN}bench_quantile_cap_inverted_pendulum",
              f"{MULTIRUN}bench_quantile_inverted_pendulum", "```",
              "", "The fraction counts training decisions (steps past the warm-up) at which "
              "the due state had not arrived and the last used one was reused; the paper "
              "reports no numbers for this experiment. Steps written to replay: the "
              "transitions the learner could train on; the rest are each episode's first Δ "
              "steps (the delay warm-up), before x_t exists, so an InvertedPendulum episode "
              "that falls within Δ steps gives none."]
    return [*lines, ""], numbers


def quantile_verdicts(numbers: dict) -> list[str]:
    """Appendix A.2 expects a pseudo-maximum's reuse of late states to cost less than the
    cap's sample inefficiency: each quantile's AUC against the cap's, at two seed stds."""
    cap = numbers["conservative_bpql"]
    if len(cap["seeds"]) < 2:
        return []
    out = [""]
    for q in QUANTILES:
        variant = numbers[f"conservative_bpql_q{q}"]
        if len(variant["seeds"]) < 2:
            continue
        gap = variant["auc"][0] - cap["auc"][0]
        spread = 2 * (variant["auc"][1] + cap["auc"][1])
        verdict = ("above the cap's" if gap > spread else "below the cap's" if -gap > spread
                   else "not distinguishable from the cap's")
        out.append(f"- **{q:g} quantile (Δ = {variant['delta']})**: AUC "
                   f"{_pm(variant['auc'], len(variant['seeds']))} against the cap's "
                   f"{_pm(cap['auc'], len(cap['seeds']))}, {verdict} (gap {gap:.1f} against "
                   f"twice the summed seed std, {spread:.1f}); it reused a late state at "
                   f"{variant['late_fraction']:.1%} of its decisions.")
    if len(out) > 1:
        out.append("- Appendix A.2 expects the pseudo-maximum to pay off (reuse costing less "
                   "than waiting for the cap); a quantile above the cap's AUC supports it, one "
                   "below contradicts it at this budget.")
    return out if len(out) > 1 else []


def _pairs(count: int) -> str:
    return f"{count} pair" if count == 1 else f"{count} pairs"


def same_machine(first: dict, second: dict) -> bool | None:
    """Whether two result records ran on one machine boot; None where both lack a boot id
    (result files exported before ``store`` recorded it). Where only one has it, the other
    ran in an earlier session, so on another machine: False."""
    a, b = first.get("machine", {}).get("boot_id"), second.get("machine", {}).get("boot_id")
    return None if a is None and b is None else a == b


def provenance(first: dict, second: dict) -> str:
    """Whether two result records share a machine and a code version, in words."""
    machine = {True: "on one machine", False: "on two machines",
               None: "machines not recorded"}[same_machine(first, second)]
    commits = first["config"].get("git_commit"), second["config"].get("git_commit")
    if None in commits or commits[0] == commits[1]:
        return machine
    return f"{machine}, code versions {commits[0][:7]} and {commits[1][:7]}"


def ran_together(first: dict, second: dict) -> bool | None:
    """Whether two runs ran start to end side by side and beside nothing else, from the
    sweep's ``queue`` entries; None where either lacks one (run before the sweep kept it)."""
    a, b = first.get("queue"), second.get("queue")
    if a is None or b is None:
        return None
    return (a["beside"] == [b["job"]] and b["beside"] == [a["job"]]
            and a["started_at_frames"] == 0 and b["started_at_frames"] == 0)


def wall_clock_section(cells: dict) -> tuple[list[str], dict]:
    """Figure 5: wall-clock of BPQL (constant) against conservative-BPQL (random).

    A ratio means something only when both runs ran on one machine: the sessions' machines
    differ in speed (InvertedPendulum runs took 400 to 900 s), so pairs known to have run on
    different boots are listed but left out of the median."""
    lines = ["### Figure 5: wall-clock, BPQL (constant) against conservative-BPQL (random)", "",
             "Each run's `wall_clock_s` (collection, updates and evaluations; one thread; each "
             "run beside one other training run on 2 cores). *Same machine*: both runs' result "
             "files carry the same boot id; *no*: different boot ids, or only one file has "
             "one (the other predates it, so ran in an earlier session); *not recorded*: both "
             "files predate the boot id, so the two may have run in different sessions, on "
             "machines of different speed. *Together*: the sweep started the two at once, "
             "from their first step, and nothing else ran beside either (`together` in the "
             "suite file).",
             "",
             "| env | delay | seed | BPQL s | conservative-BPQL s | ratio (cons. / const.) "
             "| same machine | together |",
             "|---|---|---:|---:|---:|---:|---|---|"]
    ratios: dict[bool | None, list[float]] = {True: [], False: [], None: []}
    paired: list[float] = []
    numbers = []
    for block in BLOCKS:
        constant = cells.get((block.env, "bpql", block.delay, block.frames))
        conservative = cells.get((block.env, "conservative_bpql", block.delay, block.frames))
        if constant is None or conservative is None:
            continue
        a, b = constant.by_seed(), conservative.by_seed()
        for seed in sorted(set(a) & set(b)):
            seconds_a = a[seed]["summary"]["wall_clock_s"]
            seconds_b = b[seed]["summary"]["wall_clock_s"]
            ratio = seconds_b / seconds_a
            machine = same_machine(a[seed], b[seed])
            together = ran_together(a[seed], b[seed])
            ratios[machine].append(ratio)
            if machine and together:
                paired.append(ratio)
            numbers.append({"env": block.env, "delay": block.delay, "seed": seed,
                            "bpql_s": seconds_a, "conservative_bpql_s": seconds_b,
                            "ratio": ratio, "same_machine": machine, "together": together})
            label = {True: "yes", False: "no", None: "not recorded"}
            lines.append(f"| {block.env} | {block.delay} | {seed} | {seconds_a:.0f} | "
                         f"{seconds_b:.0f} | {ratio:.3f} | {label[machine]} | "
                         f"{label[together]} |")
    summary = {}
    for machine, key, name in ((True, "same_machine", "run on the same machine"),
                               (None, "not_recorded", "whose machines were not recorded")):
        if ratios[machine]:
            values = ratios[machine]
            summary[key] = statistics.median(values)
            lines += ["", f"Median ratio over {_pairs(len(values))} {name}: "
                      f"**{statistics.median(values):.3f}** (min {min(values):.3f}, "
                      f"max {max(values):.3f})."]
    if paired:
        summary["together"] = statistics.median(paired)
        lines += ["", f"Median ratio over the {_pairs(len(paired))} that ran together (the fair "
                  f"comparison): **{statistics.median(paired):.3f}** (min {min(paired):.3f}, "
                  f"max {max(paired):.3f})."]
    if ratios[False]:
        verb = "is" if len(ratios[False]) == 1 else "are"
        lines += ["", f"{_pairs(len(ratios[False]))} ran on different machines and {verb} left "
                  "out of the medians."]
    if numbers:
        lines += ["", "The paper reports no significant difference (its Figure 5); the two runs "
                  "compute the same updates (Proposition 3.1 above), so any difference is the "
                  "delay transform, the neighbouring run and the machine's noise."]
    else:
        lines += ["", "No finished pair yet."]
    return [*lines, ""], {"pairs": numbers, "median_ratio": summary}


def cost_section(cells: dict) -> tuple[list[str], dict]:
    """The measured speed of the learning runs and what the 1M-step protocol would cost."""
    rates: dict[str, list[float]] = {}
    for cell in cells.values():
        if cell.algo == "random":
            continue
        for run in cell.runs:
            s = run["summary"]
            rates.setdefault(cell.env, []).append(s["frames"] / s["wall_clock_s"])
    lines = ["### Cost of the paper's full protocol", ""]
    numbers = {env: statistics.median(v) for env, v in rates.items()}
    for env, rate in sorted(numbers.items()):
        lines.append(f"- Measured here: {env} trains at a median {rate:.1f} steps/s "
                     f"({len(rates[env])} runs, {min(rates[env]):.1f} to {max(rates[env]):.1f}"
                     " across the sessions' machines; one thread, two runs at once on 2 cores).")
    if numbers:
        rate = min(numbers.values())
        hours = 1e6 / rate / 3600
        runs = 6 * (5 * 3 + 2) * 5  # 6 tasks, 5 delayed agents x 3 Δmax + 2 references, 5 seeds
        lines += [
            f"- One 1M-step run at {rate:.1f} steps/s: about **{hours:.1f} h** on one core. "
            f"The paper's Table 1 protocol ({runs} runs: 6 tasks, 5 delayed agents x 3 Δmax "
            f"plus 2 references, 5 seeds) would take about {runs * hours / 2 / 24:.0f} days "
            "on this 2-core machine (Ant and Humanoid have larger inputs, so more).",
            "- On one GPU (an estimate, not measured: no GPU was lent to these sessions): "
            "the 256x256 update at batch 256 is launch-bound there, a few ms per update in "
            "eager PyTorch, and the MuJoCo step stays on the CPU at about 1 ms through "
            "TorchRL; about 1.5 to 2.5 h per 1M-step run, several runs per GPU at once.",
        ]
    return [*lines, ""], {"steps_per_s": numbers}


def missing_jobs(suite: str, results_root: Path) -> list:
    """The suite's jobs without a result file, in the sweep's order (starts nothing)."""
    from sweep import suite_jobs

    return [job for job in suite_jobs(suite)
            if not result_path(results_root, job.runs_root, job.run_dir).exists()]


def remaining_section(jobs: list, results_root: Path) -> tuple[list[str], dict]:
    """What the runs not done yet cost, per experiment, at the finished runs' speed.

    From the committed result files alone: each job's whole budget at the median speed of
    its (env, kind), not the local checkpoints' progress, so the report is the same on
    every clone.
    """
    from sweep import DEFAULT_RATE, measured_rates

    rates = measured_rates(results_root)
    per_experiment: dict[str, list[float]] = {}
    for job in jobs:
        rate = rates.get((job.env_id, job.kind), DEFAULT_RATE[job.kind])
        per_experiment.setdefault(job.experiment, []).append(job.frames / rate / 3600)
    total = sum(sum(hours) for hours in per_experiment.values())
    lines = ["### Runs not done yet", ""]
    if not jobs:
        return [*lines, "None.", ""], {"core_hours": 0.0, "experiments": {}}
    lines += [f"{len(jobs)} runs, about **{total:.1f} core-hours** at the speeds measured "
              "above (one thread a run, two runs at once on this 2-core machine: about "
              f"{total / 2:.1f} h of sweeping). They are queued in this order, which "
              "`configs/benchmark/cpu_scale.yaml` sets; every missing cell in the tables "
              "above is missing for this reason only, compute not yet spent.", "",
              "| experiment | runs left | core-hours |", "|---|---:|---:|"]
    lines += [f"| `{name}` | {len(hours)} | {sum(hours):.1f} |"
              for name, hours in per_experiment.items()]
    lines += ["", *(f"- `{job.run_dir.relative_to(job.runs_root)}`" for job in jobs), ""]
    return lines, {"core_hours": total,
                   "experiments": {name: {"runs": len(hours), "core_hours": sum(hours)}
                                   for name, hours in per_experiment.items()}}


def speed_sections() -> list[str]:
    lines = ["## Speed benchmarks", "",
             "Generated by their own scripts (`benchmarks/*.py`); included as they are.", ""]
    for path in sorted((REPO / "benchmarks" / "results").glob("*.md")):
        lines += [f"### `{path.relative_to(REPO)}`", "", path.read_text().strip(), ""]
    return lines


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--suite", default="cpu_scale")
    args = parser.parse_args()
    suites = sorted(p.stem for p in (REPO / "configs" / "benchmark").glob("*.yaml"))
    if args.suite not in suites:
        parser.error(f"--suite: got {args.suite!r}; allowed: {', '.join(suites)}")
    results_root = RESULTS / args.suite
    records = load_results(results_root)
    cells = cells_of(records)
    missing_queue = missing_jobs(args.suite, results_root)
    missing = [str(job.run_dir.relative_to(job.runs_root)) for job in missing_queue]
    tables: dict = {"blocks": {}}
    lines = [
        "# Benchmarks", "",
        "Generated by `python benchmarks/learning/report.py` from the committed result files "
        "under `benchmarks/results/learning/`; do not edit by hand.", "",
        "## Learning at CPU scale (issues 4 and 6)", "",
        f"{len(records)} runs finished; {len(missing)} of the suite's runs are not done yet "
        "(listed at the end). Each number below is computed from the result files alone. "
        "**These are 100k-step (HalfCheetah) and 30k-step (InvertedPendulum) figures, against "
        "the paper's 1M steps**, with 3 seeds against its 5; the paper's numbers are quoted "
        "for reference, from its -v3/-v2 tasks.", "",
        "Run it: `python benchmarks/learning/sweep.py` (resumable; `--list` shows what is "
        "done), then `python benchmarks/learning/report.py`. One block alone, as a Hydra "
        "multirun: `python recipes/train.py -m experiment=bench_table1_half_cheetah "
        "hydra/launcher=local` (and `bench_reference_half_cheetah`, "
        "`bench_table1_inverted_pendulum`, `bench_reference_inverted_pendulum`, "
        "`bench_fig3_inverted_pendulum`, `bench_other_agents_inverted_pendulum`, "
        "`bench_quantile_cap_inverted_pendulum`, `bench_quantile_inverted_pendulum`, "
        "`bench_other_agents_half_cheetah`).", "",
        "Final return: the mean over 5 deterministic evaluation episodes at the last "
        "evaluation; mean ± sample std over seeds. AUC: the time average of the evaluation "
        "curve (trapezoid rule over the evaluations every 5000 steps). Normalized: "
        "(J - J_random) / (J_delay-free - J_random), the paper's Section 4.4 score, from the "
        "mean final returns. Normalized AUC: the same formula on the mean AUCs (ours, not the "
        "paper's).", "",
    ]
    plots = results_root / "plots"
    ablation_root = RESULTS / "sample_efficiency"
    section, tables["sample_efficiency"] = sample_efficiency_section(
        load_results(ablation_root), records, ablation_root / "plots" / "variants.png")
    lines += section
    section, tables["defaults_rerun"] = rerun_section(
        load_results(RESULTS / "defaults_rerun"), records)
    lines += section
    for block in BLOCKS:
        rows = block_rows(block, cells)
        tables["blocks"][block.slug] = rows
        lines += block_markdown(block, rows, cells)
        plot_block(block, cells, plots / f"{block.slug}.png")
    section, tables["fig3"] = fig3_section(cells, plots)
    lines += section
    section, tables["quantile"] = quantile_section(cells)
    lines += section
    section, tables["wall_clock"] = wall_clock_section(cells)
    lines += section
    section, tables["cost"] = cost_section(cells)
    lines += section
    section, tables["remaining"] = remaining_section(missing_queue, results_root)
    lines += [*section, *speed_sections()]
    tables["missing"] = missing
    (results_root / "tables.json").write_text(json.dumps(tables, indent=1) + "\n")
    (REPO / "BENCHMARKS.md").write_text("\n".join(lines).rstrip() + "\n")
    print(f"wrote BENCHMARKS.md ({len(records)} runs, {len(missing)} missing)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Every number and verdict of BENCHMARKS.md, computed from the result files as data.

Nothing here writes prose: each function returns plain dicts and lists (JSON-ready), with
verdicts as :class:`Relation` / :class:`Verdict` values, and ``render.py`` turns them into
Markdown. The experiments (which cells make a table, Figure 3's rates, the quantiles) are
read from the suite file's ``report`` section (``configs/benchmark/cpu_scale.yaml``).
"""

from __future__ import annotations

import itertools
import json
import statistics
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any

from aggregate import Cell, evaluation_returns, identical_curves, normalized_score
from omegaconf import OmegaConf
from store import REPO, result_path

#: The paper's Tables 1, 2 and 3 (1M steps, 5 seeds, -v3/-v2 tasks), for reference only:
#: (env, Δmax) -> algo -> (final return, normalized score or None).
PAPER = {
    ("HalfCheetah-v5", 5): {"random": (-285.01, None), "sac": (8608.4, None),
                            "normal_sac": (-279.5, None), "conservative_bpql": (5583.9, 0.68),
                            "bpql": (5212.7, 0.62), "delayed_sac": (4569.4, None),
                            "state_augmentation_mlp": (2442.1, None), "dcac": (2561.8, None),
                            "conservative_vdpo": (4871.9, None)},
    ("InvertedPendulum-v5", 5): {"random": (5.6, None), "sac": (964.3, None),
                                 "normal_sac": (32.2, None),
                                 "conservative_bpql": (958.8, 0.99), "bpql": (955.9, 1.00),
                                 "delayed_sac": (964.2, None),
                                 "state_augmentation_mlp": (283.1, None), "dcac": (854.7, None),
                                 "conservative_vdpo": (774.2, None)},
    ("InvertedPendulum-v5", 10): {"normal_sac": (31.3, None), "conservative_bpql": (936.9, 0.98),
                                  "bpql": (934.7, 0.97), "delayed_sac": (947.6, None),
                                  "state_augmentation_mlp": (58.7, None), "dcac": (4.9, None),
                                  "conservative_vdpo": (610.9, None)},
    ("InvertedPendulum-v5", 20): {"normal_sac": (24.3, None), "conservative_bpql": (566.9, 0.58),
                                  "bpql": (608.7, 0.58), "delayed_sac": (933.5, None),
                                  "state_augmentation_mlp": (24.3, None), "dcac": (4.1, None),
                                  "conservative_vdpo": (19.4, None)},
}
#: our agents whose paper figure is another name's: the paper does not say which view its
#: delayed-SAC used, so its figure is quoted against both
PAPER_NAME = {"delayed_sac_normal": "delayed_sac", "delayed_sac_conservative": "delayed_sac",
              "dcac_rlrd": "dcac"}
#: issue 6's and 18's agents, read against the paper and against conservative-BPQL
OTHERS = ("freeze_bpql", "delayed_sac_normal", "delayed_sac_conservative",
          "state_augmentation_mlp", "dcac", "dcac_rlrd", "conservative_vdpo", "vdpo")
#: episode lengths under the zero action (benchmarks/noop_episodes.py, committed)
NOOP_EPISODES = REPO / "benchmarks" / "results" / "noop_episodes.json"
#: how many seed stds apart two means must lie to be told apart (the report's one rule)
SEPARATION = 2


class Relation(str, Enum):
    """One mean against another, or against a reference value, at :data:`SEPARATION` seed
    stds (summed over the two, for two means)."""

    ABOVE = "above"
    BELOW = "below"
    INDISTINGUISHABLE = "indistinguishable"
    TOO_FEW_SEEDS = "too_few_seeds"


class Verdict(str, Enum):
    """A claim of the paper, read from relations."""

    HOLDS = "holds"
    NOT_SHOWN = "not_shown"
    CONTRADICTED = "contradicted"
    MIXED = "mixed"
    TOO_FEW_SEEDS = "too_few_seeds"


Stats = tuple[float, float]  # (mean, sample std) over seeds


def compare(a: Stats | None, a_seeds: int, b: Stats | None, b_seeds: int,
            min_seeds: int = 2) -> dict[str, Any]:
    """``a`` against ``b``: the gap of the means, the spread (:data:`SEPARATION` times the
    summed seed std), and the relation; too few seeds where either has fewer than
    ``min_seeds``."""
    if a is None or b is None:
        return {"relation": Relation.TOO_FEW_SEEDS, "gap": None, "spread": None}
    gap, spread = a[0] - b[0], SEPARATION * (a[1] + b[1])
    relation = (Relation.TOO_FEW_SEEDS if min(a_seeds, b_seeds) < min_seeds
                else Relation.ABOVE if gap > spread else Relation.BELOW if -gap > spread
                else Relation.INDISTINGUISHABLE)
    return {"relation": relation, "gap": gap, "spread": spread}


def against_value(stats: Stats | None, value: float | None, seeds: int = 2,
                  min_seeds: int = 2) -> Relation | None:
    """A mean against a reference figure (the paper's), at :data:`SEPARATION` seed stds; too
    few seeds under ``min_seeds`` (one seed has no spread)."""
    if stats is None or value is None:
        return None
    if seeds < min_seeds:
        return Relation.TOO_FEW_SEEDS
    mean, std = stats
    return (Relation.ABOVE if mean - SEPARATION * std > value
            else Relation.BELOW if mean + SEPARATION * std < value else Relation.INDISTINGUISHABLE)


# --- the experiments, from the suite file ---------------------------------------------------

@dataclass(frozen=True)
class Table:
    """One table: an env at a step budget, delayed agents under one delay config."""

    title: str
    slug: str
    env: str
    frames: int
    max_delay: int
    delay: str  # delay config name of the delayed agents' runs
    agents: tuple[str, ...]
    commands: tuple[str, ...]  # the Hydra multiruns that produce the table


MULTIRUN = "python recipes/train.py -m hydra/launcher=local experiment="


def report_spec(suite: str) -> dict[str, Any]:
    """The suite file's ``report`` section: ``seeds``, ``tables``, ``fig3``, ``quantile``."""
    path = REPO / "configs" / "benchmark" / f"{suite}.yaml"
    spec = OmegaConf.to_container(OmegaConf.load(path)).get("report")
    if spec is None:
        raise KeyError(f"{path} has no report section")
    return spec


def tables_of(spec: dict[str, Any]) -> list[Table]:
    return [Table(t["title"], t["slug"], t["env"], t["frames"], t["max_delay"], t["delay"],
                  tuple(t["agents"]), tuple(MULTIRUN + e for e in t["experiments"]))
            for t in spec["tables"]]


# --- Table 1 blocks -------------------------------------------------------------------------

def table_rows(table: Table, cells: dict) -> list[dict[str, Any]]:
    """The rows of one table, with the normalized scores where both references exist.

    ``normalized`` is the paper's score on final returns; ``normalized_auc`` applies the
    same formula to the AUCs, so it also counts how fast each agent got there.
    """
    random = cells.get((table.env, "random", "none", table.frames))
    delay_free = cells.get((table.env, "sac", "none", table.frames))
    rows = []
    for algo, delay in [("random", "none"), ("sac", "none"),
                        *[(a, table.delay) for a in table.agents]]:
        cell: Cell | None = cells.get((table.env, algo, delay, table.frames))
        paper = PAPER.get((table.env, table.max_delay), {}).get(PAPER_NAME.get(algo, algo),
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


def _compare_rows(a: dict, b: dict, measure: str) -> dict[str, Any]:
    return compare(a[measure], len(a["seeds"]), b[measure], len(b["seeds"]))


def table_findings(table: Table, cells: dict, seeds: int) -> dict[str, Any]:
    """A table's rows and what they say about the paper's claims."""
    rows = table_rows(table, cells)
    by_algo = {row["algo"]: row for row in rows if row["seeds"]}
    found: dict[str, Any] = {"rows": rows}
    conservative = cells.get((table.env, "conservative_bpql", table.delay, table.frames))
    constant = cells.get((table.env, "bpql", table.delay, table.frames))
    if conservative is not None and constant is not None:
        found["proposition_3_1"] = identity_findings(conservative, constant)
    cbpql = by_algo.get("conservative_bpql")
    for key, other in (("conservative_vs_normal", "normal_sac"),
                       ("beta_critic", "conservative_sac")):
        if cbpql and other in by_algo:
            found[key] = {measure: _compare_rows(cbpql, by_algo[other], measure)
                          for measure in ("final", "auc")}
    if "dcac" in by_algo and "dcac_rlrd" in by_algo:  # its paper's target against its code's
        found["dcac_target"] = {measure: _compare_rows(by_algo["dcac"], by_algo["dcac_rlrd"],
                                                       measure) for measure in ("final", "auc")}
    if cbpql and cbpql["normalized"] is not None and cbpql["paper_normalized"] is not None:
        found["normalized"] = {
            "final": cbpql["normalized"], "auc": cbpql["normalized_auc"],
            "paper": cbpql["paper_normalized"], "learned_sooner": cbpql["normalized_auc"] > 1,
            "enough_seeds": len(cbpql["seeds"]) >= 2 and len(by_algo["sac"]["seeds"]) >= 2}
    if conservative is not None:
        found["warmup"] = warmup_findings(conservative, table)
    found["others"] = other_agent_findings(rows, cells, table)
    found["missing"] = [r["algo"] for r in rows if not r["seeds"]]
    found["short"] = {r["algo"]: len(r["seeds"]) for r in rows if 0 < len(r["seeds"]) < seeds}
    return found


def written_fraction(cell: Cell) -> float | None:
    """The mean fraction of a cell's steps written to replay (the rest are each episode's
    first Δ steps, before x_t exists); None where its runs kept no replay counts."""
    runs = [r["summary"] for r in cell.runs if "replay" in r["summary"]]
    if not runs:
        return None
    return statistics.fmean(1 - s["replay"]["excluded"] / s["frames"] for s in runs)


def noop_episode_lengths(env_id: str, path: Path = NOOP_EPISODES) -> list[int]:
    """How long an episode of ``env_id`` lasts under the zero action (what the delay warm-up's
    no-ops leave the agent), from the committed measurement."""
    measured = json.loads(Path(path).read_text())
    if env_id not in measured:
        raise KeyError(f"{path} has no {env_id}: run python benchmarks/noop_episodes.py "
                       f"{env_id}")
    return measured[env_id]


def warmup_findings(conservative: Cell, table: Table) -> dict[str, Any] | None:
    """Where most of conservative-BPQL's steps fell in the delay warm-up: how many reached
    replay, and how long a no-op episode lasts; None where most steps were written."""
    written = written_fraction(conservative)
    if written is None or written >= 0.5:
        return None
    lengths = noop_episode_lengths(table.env)
    return {"written_fraction": written, "noop_median": statistics.median(lengths),
            "noop_min": min(lengths), "noop_max": max(lengths), "noop_episodes": len(lengths),
            "noop_within_delta": sum(n <= table.max_delay for n in lengths) / len(lengths)}


def same_machine(first: dict, second: dict) -> bool | None:
    """Whether two result records ran on one machine boot; None where both lack a boot id
    (result files exported before ``store`` recorded it). Where only one has it, the other
    ran in an earlier session, so on another machine: False."""
    a, b = first.get("machine", {}).get("boot_id"), second.get("machine", {}).get("boot_id")
    return None if a is None and b is None else a == b


def provenance(first: dict, second: dict) -> dict[str, Any]:
    """Whether two result records share a machine, and their code versions where they differ."""
    commits = first["config"].get("git_commit"), second["config"].get("git_commit")
    same_code = None in commits or commits[0] == commits[1]
    return {"same_machine": same_machine(first, second),
            "commits": None if same_code else [c[:7] for c in commits]}


def simulated_seeds(cell: Cell) -> list[int]:
    """The seeds whose runs simulated and checked every arrival (``check_arrivals``)."""
    return sorted(r["summary"]["seed"] for r in cell.runs
                  if r["summary"].get("arrivals_simulated"))


def identity_findings(conservative: Cell, constant: Cell) -> dict[str, Any]:
    """Proposition 3.1 run by run: conservative-BPQL (random delays) against BPQL (constant
    Δmax) at each shared seed; a pair that is not identical is named with its provenance."""
    shared, same = identical_curves(conservative, constant)
    a, b = conservative.by_seed(), constant.by_seed()
    differ = []
    for seed in sorted(set(a) & set(b)):
        if evaluation_returns(a[seed]) != evaluation_returns(b[seed]):
            differ.append({"seed": seed, **provenance(a[seed], b[seed]),
                           "finals": [r[seed]["summary"]["final_eval_return"] for r in (a, b)]})
    return {"shared": shared, "identical": same, "simulated_seeds": simulated_seeds(conservative),
            "differ": differ}


def other_agent_findings(rows: list[dict], cells: dict, table: Table) -> dict[str, Any]:
    """Issue 6's agents: each against the paper, freeze's time frozen, each against
    conservative-BPQL on AUC."""
    by_algo = {row["algo"]: row for row in rows if row["seeds"]}
    agents = {}
    for algo in OTHERS:
        row = by_algo.get(algo)
        if row is None:
            continue
        found = {"final": row["final"], "auc": row["auc"], "seeds": len(row["seeds"]),
                 "paper_final": row["paper_final"],
                 "against_paper": against_value(row["final"], row["paper_final"],
                                                len(row["seeds"])),
                 "quoted_as": PAPER_NAME.get(algo)}  # the paper's agent whose figure is quoted
        if algo == "freeze_bpql":
            cell = cells[(table.env, algo, table.delay, table.frames)]
            found["frozen_fraction"] = statistics.mean(
                r["summary"]["frozen_steps"] / r["summary"]["frames"] for r in cell.runs)
        agents[algo] = found
    cbpql = by_algo.get("conservative_bpql")
    against_cbpql = {}
    if cbpql is not None:
        for algo in agents:
            found = _compare_rows(cbpql, by_algo[algo], "auc")
            if found["relation"] is not Relation.TOO_FEW_SEEDS:
                against_cbpql[algo] = {**found, "auc": by_algo[algo]["auc"]}
    return {"agents": agents, "conservative_bpql_auc": None if cbpql is None else cbpql["auc"],
            "conservative_bpql_seeds": 0 if cbpql is None else len(cbpql["seeds"]),
            "against_conservative_bpql": against_cbpql}


def across_delays(cells: dict, tables: list[Table], algo: str) -> dict[str, Any]:
    """One agent's final return per Δmax on each env, and each Δmax against the next smaller
    (the paper: DC/AC's effectiveness deteriorates substantially as Δmax grows)."""
    found: dict[str, Any] = {}
    for env in sorted({t.env for t in tables}):
        points = []
        for table in sorted((t for t in tables if t.env == env and algo in t.agents),
                            key=lambda t: t.max_delay):
            cell = cells.get((env, algo, table.delay, table.frames))
            if cell is not None:
                points.append({"max_delay": table.max_delay, "final": cell.final(),
                               "seeds": len(cell.seeds)})
        for smaller, larger in itertools.pairwise(points):
            larger["against_smaller"] = compare(larger["final"], larger["seeds"],
                                                smaller["final"], smaller["seeds"])
        if points:
            found[env] = points
    return found


# --- Figure 3 -------------------------------------------------------------------------------

def fig3_findings(cells: dict, spec: dict[str, Any]) -> dict[str, Any]:
    """Figure 3: each agent's final return under Poisson(μ) delays over its own first μ's,
    whether conservative-BPQL's runs are one computation across μ, and the normal agent's
    deterioration."""
    from torchrl_delay.delays import TruncatedPoissonDelay

    env, frames, agents, rates = spec["env"], spec["frames"], spec["agents"], spec["rates"]
    cap = spec["max_delay"]

    def delay(rate):
        return f"poisson{float(rate)}-max{cap}"

    rows: dict[str, Any] = {}
    base = {a: cells.get((env, a, delay(rates[0]), frames)) for a in agents}
    for rate in rates:
        row: dict[str, Any] = {"rate": rate,
                               "truncated_mean": TruncatedPoissonDelay(rate, cap).mean}
        for agent in agents:
            cell = cells.get((env, agent, delay(rate), frames))
            ratio = None
            if cell is not None and base[agent] is not None and base[agent].final()[0]:
                ratio = cell.final()[0] / base[agent].final()[0]
            row[agent] = {"final": None if cell is None else cell.final(), "normalized": ratio,
                          "seeds": [] if cell is None else cell.seeds}
        rows[str(float(rate))] = row
    found: dict[str, Any] = {"rows": rows, "identity": _fig3_identity(cells, spec, delay)}
    conservative, normal = agents
    ratios = [rows[str(float(r))][conservative]["normalized"] for r in rates]
    seed_sets = {tuple(rows[str(float(r))][a]["seeds"]) for r in rates for a in agents}
    found["complete"] = None not in ratios and len(seed_sets) == 1
    if not found["complete"]:
        return found
    found["conservative_span"] = max(ratios) - min(ratios)
    seeds = len(next(iter(seed_sets)))
    finals = {r: rows[str(float(r))][normal]["final"] for r in rates}
    against_first = {str(float(r)): compare(finals[r], seeds, finals[rates[0]], seeds)["relation"]
                     for r in rates[1:]}
    found["normal_against_first_rate"] = against_first
    falls = Relation.BELOW in against_first.values()
    rises = Relation.ABOVE in against_first.values()
    found["normal_deteriorates"] = (
        Verdict.TOO_FEW_SEEDS if seeds < 2 else Verdict.MIXED if falls and rises
        else Verdict.HOLDS if falls else Verdict.CONTRADICTED if rises else Verdict.NOT_SHOWN)
    found["normal_against_conservative"] = {
        str(float(r)): compare(finals[r], seeds, rows[str(float(r))][conservative]["final"],
                               seeds)["relation"] for r in rates}
    return found


def _fig3_identity(cells: dict, spec: dict[str, Any], delay) -> dict[str, Any]:
    """Conservative-BPQL at each μ (and Table 1's at the same Δmax) against the same seed at
    the first μ: with Δmax fixed the runs are one computation (Proposition 3.1)."""
    env, frames, rates = spec["env"], spec["frames"], spec["rates"]
    runs = {rate: cells.get((env, "conservative_bpql", delay(rate), frames)) for rate in rates}
    table1 = cells.get((env, "conservative_bpql", spec["table1_delay"], frames))
    compared, differ = 0, []
    first = runs[rates[0]]
    for seed, record in ({} if first is None else first.by_seed()).items():
        others = [(str(float(rate)), runs[rate].by_seed().get(seed)) for rate in rates[1:]
                  if runs[rate] is not None]
        if table1 is not None:
            others.append(("table1", table1.by_seed().get(seed)))
        for name, other in others:
            if other is None:
                continue
            compared += 1
            if evaluation_returns(other) != evaluation_returns(record):
                differ.append({"seed": seed, "against": name, **provenance(record, other)})
    return {"compared": compared, "differ": differ}


# --- Appendix A.2 ---------------------------------------------------------------------------

def quantile_findings(cells: dict, spec: dict[str, Any]) -> dict[str, Any]:
    """Appendix A.2: pseudo-maxima at quantiles of a long-tailed delay against the cap."""
    from torchrl_delay.delays import LogNormalDelay

    env, frames = spec["env"], spec["frames"]
    process = LogNormalDelay(**spec["process"])
    variants = [("cap", "conservative_bpql", process.max_delay)]
    variants += [(q, f"conservative_bpql_q{q}", process.quantile(q)) for q in spec["quantiles"]]
    rows = {}
    for quantile, algo, delta in variants:
        cell = cells.get((env, algo, spec["delay"], frames))
        late = written = None
        if cell is not None:
            fractions, written_fractions = [], []
            for run in cell.runs:
                summary = run["summary"]
                decisions = summary["frames"] - summary["replay"]["excluded"]
                fractions.append(summary.get("late_states", 0) / max(decisions, 1))
                written_fractions.append(decisions / summary["frames"])
            late, written = statistics.fmean(fractions), statistics.fmean(written_fractions)
        rows[algo] = {"quantile": quantile, "delta": delta,
                      "final": None if cell is None else cell.final(),
                      "auc": None if cell is None else cell.auc(), "late_fraction": late,
                      "written_fraction": written, "seeds": [] if cell is None else cell.seeds}
    cap = rows["conservative_bpql"]
    against_cap = {}
    for algo, row in rows.items():
        if row is cap:
            continue
        found = compare(row["auc"], len(row["seeds"]), cap["auc"], len(cap["seeds"]))
        if found["relation"] is not Relation.TOO_FEW_SEEDS:
            against_cap[algo] = found
    return {"rows": rows, "against_cap": against_cap}


# --- Figure 5, cost, what is left -----------------------------------------------------------

def ran_together(first: dict, second: dict) -> bool | None:
    """Whether two runs ran start to end side by side and beside nothing else, from the
    sweep's ``queue`` entries; None where either lacks one (run before the sweep kept it)."""
    a, b = first.get("queue"), second.get("queue")
    if a is None or b is None:
        return None
    return (a["beside"] == [b["job"]] and b["beside"] == [a["job"]]
            and a["started_at_frames"] == 0 and b["started_at_frames"] == 0)


def wall_clock_findings(cells: dict, tables: list[Table]) -> dict[str, Any]:
    """Figure 5: wall-clock of BPQL (constant) against conservative-BPQL (random), pair by
    pair. A ratio means something only when both runs ran on one machine (the sessions'
    machines differ in speed), so pairs known to have run on different boots are listed but
    left out of the medians."""
    ratios: dict[bool | None, list[float]] = {True: [], False: [], None: []}
    paired: list[float] = []
    pairs = []
    for table in tables:
        constant = cells.get((table.env, "bpql", table.delay, table.frames))
        conservative = cells.get((table.env, "conservative_bpql", table.delay, table.frames))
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
            pairs.append({"env": table.env, "delay": table.delay, "seed": seed,
                          "bpql_s": seconds_a, "conservative_bpql_s": seconds_b,
                          "ratio": ratio, "same_machine": machine, "together": together})

    def spread(values):
        return {"median": statistics.median(values), "min": min(values), "max": max(values),
                "pairs": len(values)}

    medians = {key: spread(ratios[machine])
               for machine, key in ((True, "same_machine"), (None, "not_recorded"))
               if ratios[machine]}
    if paired:
        medians["together"] = spread(paired)
    return {"pairs": pairs, "medians": medians, "other_machines": len(ratios[False])}


def cost_findings(cells: dict) -> dict[str, Any]:
    """The measured speed of the learning runs per kind (the SAC family, DC/AC, VDPO) and
    env, and what the paper's 1M-step protocol would cost at the SAC family's slowest."""
    from sweep import job_kind

    rates: dict[str, dict[str, list[float]]] = {}
    for cell in cells.values():
        for run in cell.runs:
            kind = job_kind(run["config"]["algo"].get("loss", "sac"))
            if kind == "random":
                continue
            s = run["summary"]
            rates.setdefault(kind, {}).setdefault(cell.env, []).append(
                s["frames"] / s["wall_clock_s"])
    speeds = {kind: {env: {"median": statistics.median(v), "min": min(v), "max": max(v),
                           "runs": len(v)} for env, v in sorted(by_env.items())}
              for kind, by_env in sorted(rates.items())}
    found: dict[str, Any] = {"steps_per_s": speeds}
    if speeds.get("learning"):
        rate = min(s["median"] for s in speeds["learning"].values())
        hours = 1e6 / rate / 3600
        runs = 6 * (5 * 3 + 2) * 5  # 6 tasks, 5 delayed agents x 3 Δmax + 2 references, 5 seeds
        found["protocol"] = {"steps_per_s": rate, "hours_per_run": hours, "runs": runs,
                             "days_on_two_cores": runs * hours / 2 / 24}
    return found


def missing_jobs(suite: str, results_root: Path) -> list:
    """The suite's jobs without a result file, in the sweep's order (starts nothing)."""
    from sweep import suite_jobs

    return [job for job in suite_jobs(suite)
            if not result_path(results_root, job.runs_root, job.run_dir).exists()]


def remaining_findings(jobs: list, results_root: Path) -> dict[str, Any]:
    """What the runs not done yet cost, per experiment, at the finished runs' speed.

    From the committed files alone: each job's whole budget at the median speed of its (env,
    kind) (a kind not run yet: the SAC family's over its measured update-cost ratio), not
    the local checkpoints' progress, so the report is the same on every clone.
    """
    from sweep import measured_rates, single_rate

    rates = measured_rates(results_root)
    per_experiment: dict[str, list[float]] = {}
    for job in jobs:
        rate = single_rate(job.env_id, job.kind, rates)
        per_experiment.setdefault(job.experiment, []).append(job.frames / rate / 3600)
    return {"core_hours": sum(sum(hours) for hours in per_experiment.values()),
            "experiments": {name: {"runs": len(hours), "core_hours": sum(hours)}
                            for name, hours in per_experiment.items()},
            "runs": [str(job.run_dir.relative_to(job.runs_root)) for job in jobs]}


# --- re-measured cells ------------------------------------------------------------------------

def superseded_findings(old_cells: dict, cells: dict) -> list[dict[str, Any]]:
    """Each cell measured again after a change to its agent: the superseded runs' final
    return and AUC (mean, std) beside the current ones, and how far each mean moved. A cell
    not re-measured yet has ``new`` None."""
    rows = []
    for key in sorted(old_cells):
        old, new = old_cells[key], cells.get(key)
        row = {"env": key[0], "algo": key[1], "delay": key[2], "frames": key[3],
               "old": {"seeds": old.seeds, "final": old.final(), "auc": old.auc()},
               "new": None, "moved": None}
        if new is not None:
            row["new"] = {"seeds": new.seeds, "final": new.final(), "auc": new.auc()}
            row["moved"] = {"final": new.final()[0] - old.final()[0],
                            "auc": new.auc()[0] - old.auc()[0]}
        rows.append(row)
    return rows


# --- the versions the runs were measured on --------------------------------------------------

LOCK = REPO / "requirements.lock"
#: torch is installed before the lock, pinned in scripts/setup.sh
TORCH_PIN = "2.13.0"


def locked_versions(path: Path = LOCK) -> dict[str, str]:
    """The versions of :data:`torchrl_delay.training.records.VERSIONED` that the lock pins."""
    from torchrl_delay.training.records import VERSIONED

    pins = {"torch": TORCH_PIN}
    for line in path.read_text().splitlines():
        name, _, version = line.partition("==")
        name = name.split("[")[0].strip().lower()  # gymnasium[mujoco]==...
        if version and name in VERSIONED:
            pins[name] = version.split()[0].rstrip("\\").strip()
    return pins


def version_findings(records: list[dict], pins: dict[str, str]) -> dict[str, Any]:
    """Runs on the lock's versions, runs on others (which packages), runs that recorded
    none (measured before result files held versions)."""
    def versions(record):
        environment = record["summary"].get("environment")
        return None if environment is None else environment["versions"]

    on_lock, unrecorded, differing = 0, 0, {}
    for record in records:
        found = versions(record)
        if found is None:
            unrecorded += 1
            continue
        found = {**found, "torch": found["torch"].split("+")[0]}
        off = {name: found.get(name) for name in pins if found.get(name) != pins[name]}
        if off:
            for name, version in off.items():
                differing.setdefault(f"{name} {version}", []).append(result_key(record))
        else:
            on_lock += 1
    return {"lock": pins, "on_lock": on_lock, "unrecorded": unrecorded,
            "differing": differing}


def result_key(record: dict) -> str:
    config = record["config"]
    return (f"{config['algo']['name']}/{config['env']['name']}/{config['delay']['name']}/"
            f"seed{config['seed']}")

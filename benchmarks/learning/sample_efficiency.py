"""Issue 15's ablation: which of BPQL's code's choices make it learn sooner, from result files.

Every number is computed from the committed result files of the ``sample_efficiency``
suite (``configs/experiment/bench_sample_efficiency.yaml``: BPQL under a constant delay of
5 on HalfCheetah-v5, 60k steps, one variant of the four choices per row). Where that suite
holds no run of today's defaults, the row is read off the Table 1 runs of the
``cpu_scale`` suite (BPQL, constant 5, 100k steps, the same defaults), cut at 60k steps.

Per run: the *early return*, the mean of the evaluation returns at 25k, 30k, 35k and 40k
steps (the issue's target statistic); the AUC, the time average of the evaluation curve
up to 60k (``aggregate.area_under_curve``); the return at 60k. Per variant: mean and sample
std over seeds, and each seed's early return.
"""

from __future__ import annotations

import statistics
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from aggregate import _mean_std as _stats  # the seed statistic the report uses
from aggregate import area_under_curve, evaluation_returns
from findings import Relation, compare
from render import RELATION, SPREAD_WORDS
from store import REPO

__all__ = ["AUTHORS_CODE", "EARLY_FRAMES", "TARGET", "VARIANTS", "early_return",
           "rerun_rows", "rerun_section", "sample_efficiency_section", "variant_rows"]

#: the ablation's variants, in the order of the table
VARIANTS = {
    "today": "Table 4's choices (default init, α₀ 0.2, log-α loss, joint step)",
    "orthogonal": "orthogonal init",
    "temperature": "α₀ = 1 and the α loss (BPQL's code's temperature)",
    "orthogonal_temperature": "orthogonal init + BPQL's code's temperature",
    "authors": "all of BPQL's code's choices (+ critic step first)",
}
EARLY_FRAMES = (25_000, 30_000, 35_000, 40_000)
FRAMES = 60_000
#: the issue's target: the early return of conservative-BPQL, mean over 3 seeds
TARGET = 1400.0
#: BPQL's own code (jangwonkim-cocel/BPQL), HalfCheetah-v5, constant delay 5: mean over its
#: 3 seeds of the evaluation return at each of EARLY_FRAMES, as measured and reported in
#: issue 15 by the session that filed it (not re-run here).
AUTHORS_CODE = {25_000: 833.0, 30_000: 808.0, 35_000: 1679.0, 40_000: 2449.0}


def early_return(evaluations: Sequence[dict[str, Any]]) -> float:
    """The mean of the evaluation returns at :data:`EARLY_FRAMES`."""
    at = {e["frames"]: e["mean"] for e in evaluations}
    missing = [f for f in EARLY_FRAMES if f not in at]
    if missing:
        raise ValueError(f"evaluations: no evaluation at {missing}; the early return needs "
                         f"all of {list(EARLY_FRAMES)}")
    return statistics.fmean(at[f] for f in EARLY_FRAMES)


def _upto(evaluations: Sequence[dict[str, Any]], frames: int) -> list[dict[str, Any]]:
    return [e for e in evaluations if e["frames"] <= frames]


def _is_ablation_run(record: dict[str, Any]) -> bool:
    config = record["config"]
    return (config["env"]["id"] == "HalfCheetah-v5" and config["algo"]["name"] == "bpql"
            and config["delay"]["name"] == "constant5")


def _today_from_table1(records: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """Table 1's BPQL runs (Δmax 5, 100k steps) on today's defaults."""
    chosen = []
    for record in records:
        config = record["config"]
        # BPQL's view is the constant delay Δmax whatever the delay config: here 5
        if (config["env"]["id"] == "HalfCheetah-v5" and config["algo"]["name"] == "bpql"
                and record["summary"]["max_delay"] == 5
                and config.get("init", "default") == "default"
                and config["alpha_init"] == 0.2
                and config.get("temperature_loss", "log_alpha") == "log_alpha"
                and config.get("update_order", "joint") == "joint"):
            chosen.append(record)
    return chosen


def variant_rows(ablation: Iterable[dict[str, Any]],
                 table1: Iterable[dict[str, Any]] = ()) -> list[dict[str, Any]]:
    """One row per variant with finished runs: seeds, early return, AUC, return at 60k."""
    by_variant: dict[str, list[dict[str, Any]]] = {}
    for record in ablation:
        if _is_ablation_run(record):
            by_variant.setdefault(record["config"]["variant"], []).append(record)
    source = {name: "ablation" for name in by_variant}
    if "today" not in by_variant:
        today = [r for r in _today_from_table1(table1)
                 if max(e["frames"] for e in r["summary"]["evaluations"]) >= FRAMES]
        if today:
            by_variant["today"], source["today"] = today, "table1"
    rows = []
    for name in VARIANTS:
        runs = sorted(by_variant.get(name, []), key=lambda r: r["summary"]["seed"])
        if not runs:
            continue
        curves = [_upto(r["summary"]["evaluations"], FRAMES) for r in runs]
        early = [early_return(c) for c in curves]
        rows.append({
            "variant": name, "source": source[name],
            "seeds": [r["summary"]["seed"] for r in runs],
            "early_by_seed": early, "early": _stats(early),
            "auc": _stats([area_under_curve(c) for c in curves]),
            "at_60k": _stats([c[-1]["mean"] for c in curves]),
            "curve": _mean_curve(curves),
        })
    return rows


def _mean_curve(curves: list[list[dict[str, Any]]]) -> dict[str, list[float]]:
    frames = sorted(set.intersection(*[{e["frames"] for e in c} for c in curves]))
    at = [{e["frames"]: e["mean"] for e in c} for c in curves]
    stats = [_stats([a[f] for a in at]) for f in frames]
    return {"frames": frames, "mean": [m for m, _ in stats], "std": [s for _, s in stats]}


def verdicts(rows: list[dict[str, Any]]) -> list[str]:
    """What the rows say, computed: the best variant, the target, each against today."""
    if not rows:
        return []
    out = []
    authors = statistics.fmean(AUTHORS_CODE.values())
    best = max(rows, key=lambda r: r["early"][0])
    out.append(f"- Highest early return: **{VARIANTS[best['variant']]}**, "
               f"{best['early'][0]:.1f} ± {best['early'][1]:.1f} over seeds "
               f"{best['seeds']}; the issue's target is {TARGET:.0f}, BPQL's own code "
               f"{authors:.0f} (issue 15's measurement). "
               + ("It meets the target." if best["early"][0] >= TARGET and len(best["seeds"]) >= 3
                  else "It does not meet the target." if len(best["seeds"]) >= 3
                  else "Fewer than 3 seeds: no verdict on the target yet."))
    by_name = {row["variant"]: row for row in rows}
    if "authors" in by_name and "orthogonal_temperature" in by_name:
        first, joint = by_name["authors"], by_name["orthogonal_temperature"]
        parts, relations = [], set()
        for name, label in (("early", "early return"), ("auc", "AUC"), ("at_60k", "return at 60k")):
            c = compare(first[name], len(first["seeds"]), joint[name], len(joint["seeds"]))
            relations.add(c["relation"])
            parts.append(f"{label} {c['gap']:+.1f} ({SPREAD_WORDS} {c['spread']:.1f})")
        within = relations == {Relation.INDISTINGUISHABLE}
        out.append("- The update order alone (critic step first against one summed step, both "
                   "with orthogonal init and BPQL's code's temperature): " + "; ".join(parts)
                   + (": within seed noise on each." if within else "."))
    today = by_name.get("today")
    if today is not None:
        for row in rows:
            if row is today:
                continue
            shared = sorted(set(row["seeds"]) & set(today["seeds"]))
            mine = dict(zip(row["seeds"], row["early_by_seed"], strict=True))
            theirs = dict(zip(today["seeds"], today["early_by_seed"], strict=True))
            above = sum(mine[s] > theirs[s] for s in shared)
            c = compare(row["early"], len(row["seeds"]), today["early"], len(today["seeds"]))
            out.append(f"- {VARIANTS[row['variant']]}: early return {c['gap']:+.1f} against "
                       f"Table 4's choices; above them at {above} of {len(shared)} shared "
                       f"seeds; {RELATION[c['relation']]} them at {SPREAD_WORDS} "
                       f"({c['spread']:.1f}).")
    return out


def plot(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, max(len(rows), 1), figsize=(3.0 * max(len(rows), 1), 3.2),
                                sharey=True, squeeze=False)
    for axis, row in zip(axes[0], rows, strict=False):
        curve = row["curve"]
        axis.plot(curve["frames"], curve["mean"], label=f"ours (n={len(row['seeds'])})")
        axis.fill_between(curve["frames"],
                          [m - s for m, s in zip(curve["mean"], curve["std"], strict=True)],
                          [m + s for m, s in zip(curve["mean"], curve["std"], strict=True)],
                          alpha=0.2)
        axis.plot(list(AUTHORS_CODE), list(AUTHORS_CODE.values()), "k.",
                  label="BPQL's code (issue 15)")
        axis.set_title(row["variant"], fontsize=8)
        axis.set_xlabel("environment steps", fontsize=8)
        axis.legend(fontsize=6)
    axes[0][0].set_ylabel("evaluation return")
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=100)
    plt.close(figure)


def sample_efficiency_section(ablation: list[dict[str, Any]], table1: list[dict[str, Any]],
                              plot_path: Path) -> tuple[list[str], dict[str, Any]]:
    """The report's section (Markdown lines) and its numbers."""
    rows = variant_rows(ablation, table1)
    lines = [
        "## Sample efficiency against BPQL's own code (issue 15)", "",
        "BPQL under a constant observation delay of 5 on HalfCheetah-v5 (the paper's BPQL "
        "baseline; conservative-BPQL under uniform {1..5} delays is the same computation), "
        "the paper's hyperparameters but for the choices each row names, 60k steps. Early "
        "return: the mean of the evaluations at 25k, 30k, 35k and 40k steps (the issue's "
        "target statistic); AUC: the time average of the evaluation curve to 60k. Run it: "
        "`python benchmarks/learning/sweep.py --suite sample_efficiency`, or "
        "`python recipes/train.py -m hydra/launcher=local experiment=bench_sample_efficiency`. "
        "The last row's choices are the train defaults since issue 15 (README, Training).",
        "",
        "| variant | seeds | early return | per seed | AUC to 60k | return at 60k |",
        "|---|---|---:|---|---:|---:|",
    ]
    for row in rows:
        source = " †" if row["source"] == "table1" else ""
        lines.append(
            f"| {VARIANTS[row['variant']]}{source} | {','.join(map(str, row['seeds']))} | "
            f"{row['early'][0]:.1f} ± {row['early'][1]:.1f} | "
            f"{', '.join(f'{v:.0f}' for v in row['early_by_seed'])} | "
            f"{row['auc'][0]:.1f} ± {row['auc'][1]:.1f} | "
            f"{row['at_60k'][0]:.1f} ± {row['at_60k'][1]:.1f} |")
    authors = statistics.fmean(AUTHORS_CODE.values())
    lines.append(f"| BPQL's own code (3 seeds, issue 15's measurement, not re-run here) | | "
                 f"{authors:.1f} | | | |")
    if any(row["source"] == "table1" for row in rows):
        lines += ["", "† read off Table 1's BPQL runs (constant 5, 100k steps, the same "
                  "defaults, earlier code versions), cut at 60k steps."]
    link = plot_path.resolve().relative_to(REPO) if plot_path.resolve().is_relative_to(REPO) \
        else plot_path
    lines += ["", *verdicts(rows), "", f"![learning curves per variant]({link})", ""]
    plot(rows, plot_path)
    numbers = {"rows": [{k: v for k, v in row.items()} for row in rows],
               "authors_code": AUTHORS_CODE, "target": TARGET}
    return lines, numbers


#: the re-run cells (issue 15, step 4), in the table's order: (algo, delay config name)
RERUN_CELLS = (("sac", "none"), ("conservative_bpql", "uniform1-5"), ("bpql", "uniform1-5"),
               ("conservative_sac", "uniform1-5"), ("normal_sac", "uniform1-5"))
RERUN_FRAMES = 100_000


def _cell(records: Iterable[dict[str, Any]], algo: str, delay: str) -> list[dict[str, Any]]:
    return sorted((r for r in records
                   if r["config"]["env"]["id"] == "HalfCheetah-v5"
                   and r["config"]["algo"]["name"] == algo
                   and r["config"]["delay"]["name"] == delay
                   and int(r["config"]["total_frames"]) == RERUN_FRAMES),
                  key=lambda r: r["summary"]["seed"])


def _summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    curves = [r["summary"]["evaluations"] for r in runs]
    return {"seeds": [r["summary"]["seed"] for r in runs],
            "arrivals_simulated": [r["summary"]["seed"] for r in runs
                                   if r["summary"].get("arrivals_simulated")],
            "final": _stats([r["summary"]["final_eval_return"] for r in runs]),
            "auc": _stats([area_under_curve(c) for c in curves]),
            "early": _stats([early_return(c) for c in curves])}


def rerun_rows(new: Iterable[dict[str, Any]], old: Iterable[dict[str, Any]]
               ) -> list[dict[str, Any]]:
    """Each re-run cell on the new defaults beside the same cell on the old ones, at the
    seeds both hold (the change is new minus old)."""
    new, old = list(new), list(old)
    rows = []
    for algo, delay in RERUN_CELLS:
        fresh = _cell(new, algo, delay)
        if not fresh:
            continue
        seeds = {r["summary"]["seed"] for r in fresh}
        before = [r for r in _cell(old, algo, delay) if r["summary"]["seed"] in seeds]
        row = {"algo": algo, "delay": delay, "new": _summary(fresh),
               "old": _summary(before) if before else None}
        if before:
            row["change"] = {name: row["new"][name][0] - row["old"][name][0]
                             for name in ("final", "auc", "early")}
        rows.append(row)
    return rows


def rerun_section(new: list[dict[str, Any]], old: list[dict[str, Any]]
                  ) -> tuple[list[str], list[dict[str, Any]]]:
    """The report's table of the re-run cells (Markdown lines) and its rows."""
    rows = rerun_rows(new, old)
    lines = [
        "### Table 1 on HalfCheetah-v5 on the new defaults (issue 15, step 4)", "",
        "Each cell re-run on the defaults this section chose (`configs/train.yaml`), beside "
        "the same cell of Table 1 below (the paper's Table 4 choices), at the seeds both "
        "hold; change = new - old. Run it: `python benchmarks/learning/sweep.py --suite "
        "defaults_rerun`.", "",
        "| agent | seeds | final (new) | final (old) | change | AUC (new) | AUC (old) | change "
        "| early return (new) | early return (old) |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]

    def pm(stats):
        return f"{stats[0]:.1f} ± {stats[1]:.1f}"

    for row in rows:
        new_, old_ = row["new"], row["old"]
        if old_ is None:
            lines.append(f"| {row['algo']} | {new_['seeds']} | {pm(new_['final'])} | – | – | "
                         f"{pm(new_['auc'])} | – | – | {pm(new_['early'])} | – |")
            continue
        change = row["change"]
        lines.append(
            f"| {row['algo']} | {','.join(map(str, new_['seeds']))} | {pm(new_['final'])} | "
            f"{pm(old_['final'])} | {change['final']:+.1f} | {pm(new_['auc'])} | "
            f"{pm(old_['auc'])} | {change['auc']:+.1f} | {pm(new_['early'])} | "
            f"{pm(old_['early'])} |")
    if not rows:
        lines.append("| (no re-run has finished yet) | | | | | | | | | |")
    missing = [f"{algo} ({delay})" for algo, delay in RERUN_CELLS
               if not any(r["algo"] == algo for r in rows)]
    if missing:
        lines += ["", f"Not re-run yet: {', '.join(missing)}."]
    simulated = [f"{row['algo']} seed{'s' * (len(row['new']['arrivals_simulated']) > 1)} "
                 f"{', '.join(map(str, row['new']['arrivals_simulated']))}"
                 for row in rows if row["new"]["arrivals_simulated"]]
    lines += ["", "Arrivals simulated and checked (`check_arrivals=true`): "
              f"{'; '.join(simulated) if simulated else 'none'}; the other conservative runs "
              "skipped the delay draws, which no output can depend on."]
    identity = rerun_identity(new)
    if identity is not None:
        shared, same, checked = identity
        lines.append(
            f"BPQL under constant Δmax against conservative-BPQL on these defaults: identical "
            f"evaluation returns, episode for episode, in {same} of {len(shared)} shared seeds "
            f"({', '.join(map(str, shared))}; conservative-BPQL simulated and checked its "
            f"arrivals at {', '.join(map(str, checked)) or 'none'} of them).")
    return [*lines, ""], rows


def rerun_identity(new: Iterable[dict[str, Any]]) -> tuple[list[int], int, list[int]] | None:
    """Proposition 3.1 on the re-run: the seeds BPQL (constant Δmax) and conservative-BPQL
    share, each trained with as many seeds to its process (another stack size is another
    summation order), in how many their evaluation returns are identical, and at which
    shared seeds the conservative run simulated its arrivals; None before they share one."""
    new = list(new)
    conservative = {r["summary"]["seed"]: r for r in _cell(new, "conservative_bpql",
                                                           "uniform1-5")}
    constant = {r["summary"]["seed"]: r for r in _cell(new, "bpql", "uniform1-5")}

    def layout(run):  # seeds stacked in one process sum in another order: not comparable
        return len(run["summary"].get("process_seeds") or [0])

    shared = sorted(s for s in set(conservative) & set(constant)
                    if layout(conservative[s]) == layout(constant[s]))
    if not shared:
        return None
    same = sum(evaluation_returns(conservative[s]) == evaluation_returns(constant[s])
               for s in shared)
    checked = [s for s in shared if conservative[s]["summary"].get("arrivals_simulated")]
    return shared, same, checked

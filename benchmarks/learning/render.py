"""BENCHMARKS.md's prose: renders the findings of ``findings.py`` (data) as Markdown.

Every number here comes from the findings dict; nothing is computed but formatting.
"""

from __future__ import annotations

import math
from typing import Any

from findings import SEPARATION, Relation, Table, Verdict

LABELS = {
    "random": "random policy", "sac": "delay-free SAC", "normal_sac": "normal SAC",
    "conservative_sac": "conservative-SAC", "conservative_bpql": "conservative-BPQL (random)",
    "bpql": "BPQL (constant Δmax)", "freeze_bpql": "freeze (BPQL learner)",
    "delayed_sac_normal": "delayed-SAC (normal view)",
    "delayed_sac_conservative": "delayed-SAC (conservative view)",
    "state_augmentation_mlp": "state augmentation-MLP", "normal_bpql": "normal-BPQL",
    "dcac": "DC/AC", "dcac_rlrd": "DC/AC (its code's target)",
    "conservative_vdpo": "conservative-VDPO (random)", "vdpo": "VDPO (constant Δmax)",
}
#: a relation of one mean to another, in words
RELATION = {Relation.ABOVE: "above", Relation.BELOW: "below",
            Relation.INDISTINGUISHABLE: "not distinguishable from",
            Relation.TOO_FEW_SEEDS: "too few seeds to compare with"}
#: a relation of a mean to a reference figure, in words
AGAINST_VALUE = {Relation.ABOVE: "above", Relation.BELOW: "below",
                 Relation.INDISTINGUISHABLE: f"within {SEPARATION} seed stds of",
                 Relation.TOO_FEW_SEEDS: "one seed so far: no verdict against"}
MACHINE = {True: "on one machine", False: "on two machines", None: "machines not recorded"}
YES_NO = {True: "yes", False: "no", None: "not recorded"}
SPREAD_WORDS = "twice the summed seed std" if SEPARATION == 2 else \
    f"{SEPARATION} times the summed seed std"


def label(algo: str) -> str:
    return LABELS.get(algo, algo)


def fmt(value: float | None, digits: int = 1) -> str:
    return "–" if value is None or math.isnan(value) else f"{value:.{digits}f}"


def pm(stats, seeds: int = 2) -> str:
    """mean ± std; a single seed has no spread to show."""
    if stats is None:
        return "–"
    return f"{stats[0]:.1f}" if seeds == 1 else f"{stats[0]:.1f} ± {stats[1]:.1f}"


def provenance(found: dict[str, Any]) -> str:
    machine = MACHINE[found["same_machine"]]
    if found["commits"] is None:
        return machine
    return f"{machine}, code versions {found['commits'][0]} and {found['commits'][1]}"


def pairs(count: int) -> str:
    return f"{count} pair" if count == 1 else f"{count} pairs"


# --- Table 1 blocks -------------------------------------------------------------------------

def table(table: Table, found: dict[str, Any], seeds: int) -> list[str]:
    lines = [f"### {table.title}", "",
             f"![learning curves](benchmarks/results/learning/cpu_scale/plots/{table.slug}.png)",
             "", "| agent | delay | seeds | final return | AUC (time-average return) | "
             "normalized | normalized AUC | paper final (1M) | paper normalized (1M) |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|"]
    for row in found["rows"]:
        n = len(row["seeds"])
        lines.append(
            f"| {label(row['algo'])} | {row['delay']} | "
            f"{','.join(map(str, row['seeds'])) or 'none yet'} | {pm(row['final'], n)} | "
            f"{pm(row['auc'], n)} | {fmt(row['normalized'], 2)} | "
            f"{fmt(row['normalized_auc'], 2)} | {fmt(row['paper_final'])} | "
            f"{fmt(row['paper_normalized'], 2)} |")
    lines += ["", *table_verdicts(table, found, seeds), "", "Reproduce (each is a Hydra "
              "multirun; `benchmarks/learning/sweep.py` runs them all as one queue):", "",
              "```bash", *table.commands, "```", ""]
    return lines


def table_verdicts(table: Table, found: dict[str, Any], seeds: int) -> list[str]:
    by_algo = {row["algo"]: row for row in found["rows"]}
    out = []
    if "proposition_3_1" in found:
        out.append(proposition_3_1(found["proposition_3_1"]))

    def shown(algo, measure="final"):
        return pm(by_algo[algo][measure], len(by_algo[algo]["seeds"]))

    if "conservative_vs_normal" in found:
        def claim(c: dict) -> str:
            verdict = {Relation.TOO_FEW_SEEDS: "needs two seeds of each before a verdict",
                       Relation.ABOVE: "holds"}.get(c["relation"], "is not shown at this budget")
            return (f"the claim {verdict} (gap {c['gap']:.1f} against {SPREAD_WORDS}, "
                    f"{c['spread']:.1f})")

        c = found["conservative_vs_normal"]
        out.append(
            f"- **Conservative ≫ normal**: conservative-BPQL {shown('conservative_bpql')} "
            f"against normal SAC {shown('normal_sac')} on final return: {claim(c['final'])}; "
            f"on AUC (the whole curve, less at the mercy of one evaluation) "
            f"{shown('conservative_bpql', 'auc')} against {shown('normal_sac', 'auc')}: "
            f"{claim(c['auc'])}.")
    if "beta_critic" in found:
        few = found["beta_critic"]["final"]["relation"] is Relation.TOO_FEW_SEEDS
        out.append(
            f"- **BPQL's beta critic against conservative-SAC** (Figure 4): final return "
            f"{shown('conservative_bpql')} against {shown('conservative_sac')}, AUC "
            f"{shown('conservative_bpql', 'auc')} against {shown('conservative_sac', 'auc')} "
            "(the AUC measures sample efficiency, the paper's point)"
            + (" (fewer than two seeds each so far)" if few else "") + ".")
    if "dcac_target" in found:
        c = found["dcac_target"]
        out.append(
            f"- **DC/AC's paper target against its code's recursion** (`algo.dcac_target`, "
            f"where the authors' code and paper disagree): final return {shown('dcac')} against "
            f"{shown('dcac_rlrd')}, {RELATION[c['final']['relation']]} it; AUC "
            f"{shown('dcac', 'auc')} against {shown('dcac_rlrd', 'auc')}, "
            f"{RELATION[c['auc']['relation']]} it (at {SPREAD_WORDS}).")
    if "normalized" in found:
        n = found["normalized"]
        out.append(
            f"- **Delay-free normalized score**: conservative-BPQL {n['final']:.2f} on "
            f"final returns and {n['auc']:.2f} on AUCs here, against the paper's "
            f"{n['paper']:.2f} at 1M steps: a {table.frames // 1000}k-step score, where the "
            "delay-free agent is early in its learning too; the AUC score weighs the whole "
            "curve, so it also counts how much later the delayed agent learned"
            + (", and above 1 its curve lay above the delay-free agent's on average: at this "
               "budget it learned sooner, which the paper does not report"
               if n["learned_sooner"] else "")
            + ("" if n["enough_seeds"] else " (fewer than two seeds each so far)") + ".")
    if found.get("warmup"):
        w = found["warmup"]
        out.append(
            f"- **The delay warm-up ate most episodes**: only {w['written_fraction']:.0%} of "
            f"conservative-BPQL's steps reached replay. Each episode's first Δmax = "
            f"{table.max_delay} steps are no-ops, before x_t exists, and an episode of "
            f"{table.env} under no-ops lasts a median of {w['noop_median']:g} steps "
            f"({w['noop_min']} to {w['noop_max']}; {w['noop_within_delta']:.0%} end within "
            f"{table.max_delay}; {w['noop_episodes']} seeds), so most episodes end before the "
            "agent acts or soon after, whatever it learned: the returns say more about the "
            "warm-up than about the agents. The paper names the warm-up (Section 4, "
            "computational overheads) but not what its agents do during it.")
    out += other_agents(found["others"], table)
    if found["missing"]:
        out.append(f"- Missing cells (queued, not run yet; see *Runs not done yet*): "
                   f"{', '.join(map(label, found['missing']))}.")
    if found["short"]:
        out.append(f"- Cells with fewer than {seeds} seeds so far (seeds done): "
                   + ", ".join(f"{label(a)} ({n})" for a, n in found["short"].items()) + ".")
    return out


def arrivals_note(simulated: list[int]) -> str:
    """Which of a conservative cell's seeds simulated and checked their arrivals."""
    if not simulated:
        return ("no run here simulated its arrivals: the transform skipped the delay draws, "
                "which no output can depend on")
    seeds = "seed" + "s" * (len(simulated) > 1) + " " + ", ".join(map(str, simulated))
    return (f"arrivals simulated and checked in {seeds}; the other runs skipped the delay "
            "draws, which no output can depend on")


def proposition_3_1(found: dict[str, Any]) -> str:
    text = (f"- **Proposition 3.1 in practice** (conservative-BPQL under random delays ≈ BPQL "
            f"under constant Δmax): the evaluation returns are identical, episode for episode, "
            f"in {found['identical']} of {found['shared']} shared seeds "
            f"({arrivals_note(found['simulated_seeds'])}). Same seed, same networks, same "
            "draws: the conservative agent's inputs do not depend on the delays, so the two "
            "runs are the same computation")
    if not found["differ"]:
        return text + ", and the paper's *nearly identical* is *identical* here."
    differ = [f"seed {d['seed']} ({provenance(d)}; final {d['finals'][0]:.1f} against "
              f"{d['finals'][1]:.1f})" for d in found["differ"]]
    return (text + " only where every floating-point operation rounds the same way, which two "
            "CPUs need not do, and training amplifies the first difference; not identical: "
            + ", ".join(differ) + ".")


def other_agents(found: dict[str, Any], table: Table) -> list[str]:
    out = []
    for algo, agent in found["agents"].items():
        text = (f"- **{label(algo)}**: final return {pm(agent['final'], agent['seeds'])}, "
                f"AUC {pm(agent['auc'], agent['seeds'])}")
        if agent["against_paper"] is not None:
            text += (f"; {AGAINST_VALUE[agent['against_paper']]} the paper's "
                     f"{agent['paper_final']:.1f} at 1M steps")
            if agent["quoted_as"] == "delayed_sac":
                text += " (the paper does not say which view its delayed-SAC used)"
            elif agent["quoted_as"] is not None:
                text += f" (the paper's {label(agent['quoted_as'])}, the authors' code)"
        if "frozen_fraction" in agent:
            text += (f"; frozen (no-op) for {agent['frozen_fraction']:.0%} of its steps on "
                     "average, which replay excludes")
        out.append(text + ".")
    if found["against_conservative_bpql"]:
        compared = [f"{RELATION[c['relation']]} {label(algo)}'s {c['auc'][0]:.1f}"
                    for algo, c in found["against_conservative_bpql"].items()]
        out.append(f"- **Conservative-BPQL against the other agents** (the paper: the best on "
                   f"every task), on AUC at {SPREAD_WORDS}: "
                   f"{pm(found['conservative_bpql_auc'], found['conservative_bpql_seeds'])}, "
                   f"{'; '.join(compared)}.")
    augmentation = found["agents"].get("state_augmentation_mlp")
    if augmentation and augmentation["against_paper"] is Relation.ABOVE:
        out.append("- **State augmentation-MLP disagrees with the paper**: ours is above "
                   f"the paper's figure, at {table.frames // 1000}k steps against "
                   "its 1M. Its critic is Wang et al.'s delay-reconciled Q(s_t, a_t) on "
                   "the true state, used in training only; our actor's input adds a mask "
                   "and the state's age, and their auxiliary losses are left out (see "
                   "`configs/algo/state_augmentation_mlp.yaml`). The paper does not give "
                   "its variant's settings, so we cannot say which difference accounts "
                   "for the gap.")
    return out


def across_delays(found: dict[str, Any], algo: str) -> list[str]:
    """An agent's final return as Δmax grows, each Δmax against the next smaller."""
    out = []
    for env, points in found.items():
        if len(points) < 2:
            continue
        parts = [f"Δmax {p['max_delay']}: {pm(p['final'], p['seeds'])}"
                 + ("" if "against_smaller" not in p else
                    f" ({RELATION[p['against_smaller']['relation']]} the Δmax "
                    f"{points[i - 1]['max_delay']} return)") for i, p in enumerate(points)]
        out.append(f"- **{label(algo)} as Δmax grows** ({env}; the paper: it deteriorates "
                   f"substantially): " + "; ".join(parts) + ".")
    return out


# --- Figure 3 -------------------------------------------------------------------------------

def fig3(found: dict[str, Any], spec: dict[str, Any]) -> list[str]:
    conservative, normal = spec["agents"]
    lines = [
        f"### Figure 3 at CPU scale: invariance in μ ({spec['env']}, Poisson(μ) truncated to "
        f"{{0..{spec['max_delay']}}}, {spec['frames'] // 1000}k steps)", "",
        "![normalized return against μ](benchmarks/results/learning/cpu_scale/plots/fig3.png)",
        "",
        "The normal agent is **normal-BPQL**: BPQL's learner (actor on x_t, beta critic on "
        "s_t) with the normal agent's usage rule (Definition 1: states in generation order, "
        "one new state a step) and its variable-length x_t padded to Δmax with the age. Only "
        "the usage rule differs from conservative-BPQL, which is what Figure 3 is about; "
        "the memoryless normal SAC of Table 1 stays near the random policy at these "
        "budgets, and a ratio of two near-random returns says nothing. Expect the normal "
        "agent's age to ratchet up to the largest delay seen so far in the episode (it never "
        "decreases, see README's findings): with small μ that stays well below "
        f"{spec['max_delay']}, with large μ it reaches {spec['max_delay']} soon, where it uses "
        "what the conservative agent uses. The paper ran Figure 3 on HalfCheetah at 1M steps; "
        f"this is {spec['env'].split('-')[0]} at {spec['frames'] // 1000}k.", "",
        f"| μ | E_λ[Δ] (truncated) | {label(conservative).split(' (')[0]} final | normalized "
        f"| {label(normal)} final | normalized |", "|---:|---:|---:|---:|---:|---:|"]
    for row in found["rows"].values():
        parts = [f"{row['rate']:g}", f"{row['truncated_mean']:.2f}"]
        for agent in spec["agents"]:
            parts += [pm(row[agent]["final"], len(row[agent]["seeds"])),
                      fmt(row[agent]["normalized"], 2)]
        lines.append("| " + " | ".join(parts) + " |")
    lines += ["", "```bash", f"python recipes/train.py -m hydra/launcher=local "
              f"experiment={spec['experiment']}", "```", "", *fig3_verdicts(found, spec), ""]
    return lines


def fig3_verdicts(found: dict[str, Any], spec: dict[str, Any]) -> list[str]:
    out = []
    identity = found["identity"]
    if identity["compared"]:
        differ = [f"seed {d['seed']}, "
                  + ("Table 1's uniform {1.." + str(spec["max_delay"]) + "}"
                     if d["against"] == "table1" else f"μ = {float(d['against']):g}")
                  + f" ({provenance(d)})" for d in identity["differ"]]
        out.append(
            "- **Invariance in μ, run by run**: with Δmax fixed the conservative agent's "
            "inputs do not depend on the delays (Proposition 3.1), so at one seed its runs at "
            "every μ, and Table 1's at uniform delays {1.." + str(spec["max_delay"]) + "}, are "
            f"one computation: {identity['compared'] - len(differ)} of {identity['compared']} "
            "runs have the same evaluation returns, episode for episode, as the same seed at "
            f"μ = {spec['rates'][0]:g}"
            + ("." if not differ else "; not identical: " + ", ".join(differ)
               + " (another CPU or code version need not round every operation the same way, "
               "and training amplifies the first difference)."))
    if not found["complete"]:
        return [*out, "- Not all μ are done yet with the same seeds for both agents; no "
                      "verdict on the normalized returns (a ratio of means over different "
                      "seeds would measure the seeds)."]
    rates = spec["rates"]
    out.append(f"- **Invariance in μ**: conservative-BPQL's normalized return spans "
               f"{found['conservative_span']:.2f} over μ = {rates[0]:g}..{rates[-1]:g} (the "
               "paper: flat).")
    verdict = found["normal_deteriorates"]
    if verdict is Verdict.TOO_FEW_SEEDS:
        return [*out, "- The normal agent needs two seeds at every μ before a verdict."]
    words = {Verdict.HOLDS: "supports it", Verdict.CONTRADICTED: "contradicts it",
             Verdict.MIXED: "is mixed", Verdict.NOT_SHOWN: "does not show it at this budget"}
    out.append(
        "- **The normal agent deteriorates as μ grows** (the paper's Figure 3): normal-BPQL's "
        f"final return at each μ against its μ = {rates[0]:g} return, at {SPREAD_WORDS}: "
        + "; ".join(f"μ = {float(r):g} {RELATION[rel]} it"
                    for r, rel in found["normal_against_first_rate"].items())
        + f". Ours {words[verdict]}.")
    out.append(
        "- **Normal against conservative, absolute**: Theorem 3.3's 0 ≤ J_meta − J*_max says "
        "the meta-policy (the optimal constant-delay policy for each realized delay) does at "
        "least as well as the optimal conservative one, the gap closing as E_λ[Δ] → Δmax; "
        "learned agents need not. Normal-BPQL's final return against "
        "conservative-BPQL's: " + "; ".join(
            f"μ = {float(r):g} {RELATION[rel]} it"
            for r, rel in found["normal_against_conservative"].items()) + ".")
    return out


# --- Appendix A.2 ---------------------------------------------------------------------------

def quantile(found: dict[str, Any], spec: dict[str, Any]) -> list[str]:
    p = spec["process"]
    lines = [f"### Quantile cut-off (Appendix A.2): log-normal delays (μ {p['mu']}, σ "
             f"{p['sigma']}, cap {p['cap']}), {spec['env']}, {spec['frames'] // 1000}k steps",
             "", "| agent Δ | seeds | final return | AUC | late states reused (fraction of "
             "decisions) | steps written to replay (fraction) |", "|---|---|---:|---:|---:|---:|"]
    for row in found["rows"].values():
        name = "cap (true maximum)" if row["quantile"] == "cap" else f"{row['quantile']:g} quantile"
        n = len(row["seeds"])
        lines.append(f"| {name}: Δ = {row['delta']} | "
                     f"{','.join(map(str, row['seeds'])) or 'none yet'} | {pm(row['final'], n)} "
                     f"| {pm(row['auc'], n)} | {fmt(row['late_fraction'], 3)} | "
                     f"{fmt(row['written_fraction'], 3)} |")
    cap = found["rows"]["conservative_bpql"]
    if found["against_cap"]:
        lines.append("")
        for algo, c in found["against_cap"].items():
            row = found["rows"][algo]
            words = {Relation.ABOVE: "above the cap's", Relation.BELOW: "below the cap's",
                     Relation.INDISTINGUISHABLE: "not distinguishable from the cap's"}
            lines.append(
                f"- **{row['quantile']:g} quantile (Δ = {row['delta']})**: AUC "
                f"{pm(row['auc'], len(row['seeds']))} against the cap's "
                f"{pm(cap['auc'], len(cap['seeds']))}, {words[c['relation']]} (gap "
                f"{c['gap']:.1f} against {SPREAD_WORDS}, {c['spread']:.1f}); it reused a "
                f"late state at {row['late_fraction']:.1%} of its decisions.")
        lines.append("- Appendix A.2 expects the pseudo-maximum to pay off (reuse costing less "
                     "than waiting for the cap); a quantile above the cap's AUC supports it, one "
                     "below contradicts it at this budget.")
    lines += ["", "```bash", *(f"python recipes/train.py -m hydra/launcher=local experiment={e}"
                               for e in spec["experiments"]), "```",
              "", "The fraction counts training decisions (steps past the warm-up) at which "
              "the due state had not arrived and the last used one was reused; the paper "
              "reports no numbers for this experiment. Steps written to replay: the "
              "transitions the learner could train on; the rest are each episode's first Δ "
              "steps (the delay warm-up), before x_t exists, so an InvertedPendulum episode "
              "that falls within Δ steps gives none.", ""]
    return lines


# --- Figure 5, cost, what is left -----------------------------------------------------------

def wall_clock(found: dict[str, Any]) -> list[str]:
    lines = ["### Figure 5: wall-clock, BPQL (constant) against conservative-BPQL (random)", "",
             "Each run's `wall_clock_s` (collection, updates and evaluations; one thread; each "
             "run beside one other training run on 2 cores). *Same machine*: both runs' result "
             "files carry the same boot id; *no*: different boot ids, or only one file has "
             "one (the other predates it, so ran in an earlier session); *not recorded*: both "
             "files predate the boot id, so the two may have run in different sessions, on "
             "machines of different speed. *Together*: the sweep started the two at once, "
             "from their first step, and nothing else ran beside either (`together` in the "
             "suite file).", "",
             "| env | delay | seed | BPQL s | conservative-BPQL s | ratio (cons. / const.) "
             "| same machine | together |", "|---|---|---:|---:|---:|---:|---|---|"]
    for p in found["pairs"]:
        lines.append(f"| {p['env']} | {p['delay']} | {p['seed']} | {p['bpql_s']:.0f} | "
                     f"{p['conservative_bpql_s']:.0f} | {p['ratio']:.3f} | "
                     f"{YES_NO[p['same_machine']]} | {YES_NO[p['together']]} |")
    medians = found["medians"]
    for key, name in (("same_machine", "run on the same machine"),
                      ("not_recorded", "whose machines were not recorded")):
        if key in medians:
            m = medians[key]
            lines += ["", f"Median ratio over {pairs(m['pairs'])} {name}: "
                      f"**{m['median']:.3f}** (min {m['min']:.3f}, max {m['max']:.3f})."]
    if "together" in medians:
        m = medians["together"]
        lines += ["", f"Median ratio over the {pairs(m['pairs'])} that ran together (the fair "
                  f"comparison): **{m['median']:.3f}** (min {m['min']:.3f}, "
                  f"max {m['max']:.3f})."]
    if found["other_machines"]:
        verb = "is" if found["other_machines"] == 1 else "are"
        lines += ["", f"{pairs(found['other_machines'])} ran on different machines and {verb} "
                  "left out of the medians."]
    if found["pairs"]:
        lines += ["", "The paper reports no significant difference (its Figure 5); the two runs "
                  "compute the same updates (Proposition 3.1 above), so any difference is the "
                  "delay transform, the neighbouring run and the machine's noise."]
    else:
        lines += ["", "No finished pair yet."]
    return [*lines, ""]


def cost(found: dict[str, Any]) -> list[str]:
    lines = ["### Cost of the paper's full protocol", ""]
    kinds = {"learning": "the SAC family", "dcac": "DC/AC", "vdpo": "VDPO"}
    for kind, by_env in found["steps_per_s"].items():
        for env, s in by_env.items():
            lines.append(f"- Measured here: {env}, {kinds.get(kind, kind)}, trains at a median "
                         f"{s['median']:.1f} steps/s ({s['runs']} runs, {s['min']:.1f} to "
                         f"{s['max']:.1f} across the sessions' machines; one thread, two runs "
                         "at once on 2 cores).")
    if "protocol" in found:
        p = found["protocol"]
        lines += [
            f"- One 1M-step run at {p['steps_per_s']:.1f} steps/s: about "
            f"**{p['hours_per_run']:.1f} h** on one core. The paper's Table 1 protocol "
            f"({p['runs']} runs: 6 tasks, 5 delayed agents x 3 Δmax plus 2 references, 5 seeds) "
            f"would take about {p['days_on_two_cores']:.0f} days on this 2-core machine (Ant "
            "and Humanoid have larger inputs, so more).",
            "- On one GPU (an estimate, not measured: no GPU was lent to these sessions): "
            "the 256x256 update at batch 256 is launch-bound there, a few ms per update in "
            "eager PyTorch, and the MuJoCo step stays on the CPU at about 1 ms through "
            "TorchRL; about 1.5 to 2.5 h per 1M-step run, several runs per GPU at once.",
        ]
    return [*lines, ""]


def remaining(found: dict[str, Any], suite: str) -> list[str]:
    lines = ["### Runs not done yet", ""]
    if not found["runs"]:
        return [*lines, "None.", ""]
    total = found["core_hours"]
    lines += [f"{len(found['runs'])} runs, about **{total:.1f} core-hours** at the speeds "
              "measured above (one thread a run, two runs at once on this 2-core machine: "
              f"about {total / 2:.1f} h of sweeping). They are queued in this order, which "
              f"`configs/benchmark/{suite}.yaml` sets; every missing cell in the tables above "
              "is missing for this reason only, compute not yet spent.", "",
              "| experiment | runs left | core-hours |", "|---|---:|---:|"]
    lines += [f"| `{name}` | {e['runs']} | {e['core_hours']:.1f} |"
              for name, e in found["experiments"].items()]
    return [*lines, "", *(f"- `{run}`" for run in found["runs"]), ""]


def superseded(found: list[dict[str, Any]], reason: str) -> list[str]:
    """The cells measured again after a change to their agent: before, after, moved."""
    lines = [reason, "",
             "| cell | seeds | final before | final now | moved | AUC before | AUC now | moved |",
             "|---|---|---:|---:|---:|---:|---:|---:|"]
    for row in found:
        old, new, moved = row["old"], row["new"], row["moved"]
        name = f"{label(row['algo'])}, {row['env']}, {row['delay']}, {row['frames'] // 1000}k"
        seeds = len(old["seeds"]) if new is None else f"{len(old['seeds'])} / {len(new['seeds'])}"
        now = ("not re-measured yet",) * 2 if new is None else \
            (pm(new["final"], len(new["seeds"])), pm(new["auc"], len(new["seeds"])))
        shift = ("",) * 2 if moved is None else (f"{moved['final']:+.1f}", f"{moved['auc']:+.1f}")
        lines.append(f"| {name} | {seeds} | {pm(old['final'], len(old['seeds']))} | {now[0]} | "
                     f"{shift[0]} | {pm(old['auc'], len(old['seeds']))} | {now[1]} | "
                     f"{shift[1]} |")
    return [*lines, ""]


def versions(found: dict[str, Any]) -> list[str]:
    """Which versions the runs were measured on, against ``requirements.lock``."""
    lock = ", ".join(f"{name} {version}" for name, version in found["lock"].items())
    lines = ["### Versions", "",
             f"The lock (`requirements.lock`, torch from `scripts/setup.sh`): {lock}. "
             f"{found['on_lock']} runs were measured on exactly these; {found['unrecorded']} "
             "recorded no versions (their result files predate the record: torch 2.13.0, "
             "the other libraries within `pyproject.toml`'s ranges at the time).", ""]
    for version, runs in sorted(found["differing"].items()):
        lines.append(f"- on {version}, not the lock's: {len(runs)} runs ({', '.join(runs[:5])}"
                     f"{', ...' if len(runs) > 5 else ''})")
    return [*lines, ""]

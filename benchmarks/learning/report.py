"""Writes BENCHMARKS.md, BENCHMARKS.json and the figures from the committed result files.

``python benchmarks/learning/report.py [--suite cpu_scale]``

The suite file's ``report`` section says which cells make each table and which other suites
and files are read beside them. Every number is computed here, as data, from the tidy
tables of ``tidy.py`` with the statistics of ``stats.py``, into ``BENCHMARKS.json``; the
prose is one template (``report.md.j2``) that fills the numbers in. The speed benchmarks'
Markdown tables (``benchmarks/results/*.md``) go, as they are, into ``docs/speed.md``
(``speed.md.j2``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import statistics
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import jinja2
import numpy as np
import pandas as pd
import stats
import tidy
from omegaconf import DictConfig, OmegaConf
from store import REPO, RESULTS
from suites import (
    SuiteError,
    entry_label,
    estimate_s,
    job_kind,
    load_suite,
    measured_rates,
    processes,
    report_spec,
    suite_names,
    suite_path,
    suite_seeds_per_process,
)

from torchrl_delay.checks import OneLineParser
from torchrl_delay.training.records import VERSIONED

HERE = Path(__file__).resolve().parent
PAPER = OmegaConf.to_container(OmegaConf.load(HERE / "paper.yaml"))
NOOP_EPISODES = REPO / "benchmarks" / "results" / "noop_episodes.json"
#: the named learner choices (configs/learner/*.yaml), as ``tidy.learner_choices`` words
LEARNER_CHOICES = {
    name: tidy.learner_choices({"algo": {"loss": "sac"}, **OmegaConf.to_container(
        OmegaConf.load(REPO / "configs" / "learner" / file))})
    for name, file in (("Table 4's", "table4.yaml"), ("the library's defaults", "bpql_code.yaml"))}
LOCK = REPO / "requirements.lock"
TORCH_PIN = "2.13.0"  # installed before the lock (scripts/setup.sh)


def label(agent: str) -> str:
    name, _, variant = agent.partition(":")
    return PAPER["labels"].get(name, name) + (f" [{variant}]" if variant else "")


def task_of(table: dict) -> str:
    """A table's task and Δmax, as the verdicts' summary names it."""
    return f"{table['env']}, Δ {table['max_delay']}"


def select(runs: pd.DataFrame, **keys: Any) -> pd.DataFrame:
    mask = np.ones(len(runs), bool)
    for key, value in keys.items():
        mask &= (runs[key] == value).to_numpy()
    return runs[mask].sort_values("seed")


def compare(x: pd.DataFrame, y: pd.DataFrame, measures: tuple[str, ...],
            names: tuple[str, str], task: str | None = None) -> dict | None:
    """P(X > Y) and the exact test's p-value on each measure, over the runs that have it
    (None for a measure where a side has none), labelled with the two sides' ``names`` and
    the ``task`` for the verdicts' summary; None where a cell has no run. The verdicts are
    their families' (:func:`family`)."""
    if x.empty or y.empty:
        return None
    found = {}
    for m in measures:
        found[m] = stats.improvement(x[m].dropna().to_numpy(), y[m].dropna().to_numpy())
        if found[m] is not None:
            found[m] = _named(found[m], names, task)
    return found


def _named(found: dict | None, names: tuple[str, str], task: str) -> dict | None:
    """A :func:`stats.improvement` labelled as :func:`compare` labels its measures."""
    return None if found is None else found | {"x": names[0], "y": names[1], "task": task}


def family(where: str, measure: str, members: Iterable[dict | None]) -> dict | None:
    """Decides ``members`` (one measure's comparisons in one section; None where a cell has
    no run) as one family, by Holm's correction of their exact p-values, and describes the
    family; None where it has no member. Each member is stamped with the family's ``where``
    and ``measure``."""
    members = [m for m in members if m is not None]
    if not members:
        return None
    stats.decide(members)
    for member in members:
        member |= {"where": where, "measure": MEASURES[measure]}
    verdicts = [m["verdict"] for m in members]
    return {"where": where, "measure": MEASURES[measure], "size": len(members),
            "runs": sorted({tuple(m["n"]) for m in members}),
            "better": verdicts.count(stats.BETTER), "worse": verdicts.count(stats.WORSE),
            "not_decided": len(verdicts) - verdicts.count(stats.BETTER)
            - verdicts.count(stats.WORSE)}


def families(where: str, found: Iterable[dict | None], measures: tuple[str, ...]) -> list[dict]:
    """One family per measure of ``found`` (:func:`compare`'s results)."""
    found = [f for f in found if f is not None]
    return [f for f in (family(where, m, [c.get(m) for c in found]) for m in measures)
            if f is not None]


def curve(cell: pd.DataFrame, evaluations: pd.DataFrame, until: int | None = None) -> dict:
    """The IQM learning curve of a cell's runs with its 95 % CI band, over the evaluations
    every run holds."""
    rows = evaluations[evaluations["file"].isin(set(cell["file"]))]
    if until is not None:
        rows = rows[rows["frames"] <= until]
    table = rows.pivot_table(index="file", columns="frames", values="return").dropna(axis=1)
    return {"frames": [int(f) for f in table.columns], **stats.curve(table.to_numpy())}


def identity(a: pd.DataFrame, b: pd.DataFrame) -> dict:
    """Proposition 3.1 run by run: at each shared seed, are the evaluation returns (every
    episode of every evaluation) equal?"""
    a, b = a.set_index("seed"), b.set_index("seed")
    shared = sorted(set(a.index) & set(b.index))
    differ = [int(s) for s in shared if a.loc[s, "returns"] != b.loc[s, "returns"]]
    apart = [s for s in differ
             if set(a.loc[s, "commits"]) != set(b.loc[s, "commits"])
             or a.loc[s, "cpu"] != b.loc[s, "cpu"] or a.loc[s, "versions"] != b.loc[s, "versions"]]
    return {"shared": len(shared), "identical": len(shared) - len(differ), "differ": differ,
            "apart": apart,
            "simulated": [int(s) for s in a.index[a["arrivals_simulated"]]]}


def cell_row(agent: str, cell: pd.DataFrame, references: dict | None, paper: dict) -> dict:
    row = {"agent": agent, "label": label(agent), "seeds": [int(s) for s in cell["seed"]],
           "final": stats.interval(cell["final"]),
           "final_window": stats.interval(cell["final_window"]),
           "auc": stats.interval(cell["auc"]),
           "written": None if cell.empty else float(cell["written"].mean()),
           "paper_final": paper.get(agent, [None, None])[0],
           "paper_normalized": paper.get(agent, [None, None])[1],
           "code": code_of(cell)}
    if references is not None and not cell.empty:
        for measure in ("final", "auc"):
            row[f"normalized_{measure}"] = stats.interval(normalized(cell, references, measure))
    return row


def code_of(cells: pd.DataFrame) -> dict:
    """What runs trained on: their distinct commits over every recorded stretch, the
    training-code files that differ between them (:func:`tidy.code_spread`), and how many
    runs do not record their first stretch's commit."""
    commits = [c for run in cells.get("commits", []) for c in run]
    return {**tidy.code_spread(commits),
            "unknown_first": int((cells.get("first_stretch", pd.Series(dtype=str))
                                  != "known").sum())}


def reference_cells(runs: pd.DataFrame, table: dict) -> dict[str, pd.DataFrame]:
    """The table's delay-free references (random policy, delay-free SAC), from the suite
    its ``references`` key names where it has one, else from its own runs."""
    where = {"env": table["env"], "total_frames": table["frames"], "delay": "none"}
    if "references" in table:
        where["suite"] = table["references"]
    return {a: select(runs, agent=a, **where) for a in ("random", "sac")}


def reference_means(cells: dict[str, pd.DataFrame]) -> dict | None:
    """The references' mean final returns (the last evaluation's and the window's) and AUC,
    the ends of the normalized score; None where either reference has no run."""
    if any(cells[a].empty for a in ("random", "sac")):
        return None
    return {a: {m: cells[a][m].mean() for m in ("final", "final_window", "auc")}
            for a in ("random", "sac")}


def normalized(cell: pd.DataFrame, references: dict | None, measure: str = "final") -> \
        pd.Series | None:
    """(J - J_random) / (J_delay-free - J_random) per run; None without the references."""
    if references is None:
        return None
    low, high = references["random"][measure], references["sac"][measure]
    return (cell[measure] - low) / (high - low)


def table_runs(runs: pd.DataFrame, table: dict, suite: str) -> pd.DataFrame:
    """The runs a table reads: its suite's, and its references' suite's."""
    return runs[runs["suite"].isin({table.get("suite", suite), table.get("references")})]


def agent_runs(runs: pd.DataFrame, table: dict) -> pd.DataFrame:
    """Of a table's runs, those its agents' cells are read from: not the references'
    suite's."""
    return runs[runs["suite"] != table["references"]] if "references" in table else runs


def choices_within(cells: dict[str, pd.DataFrame]) -> list[dict] | None:
    """Which cells of a table are on which learner choices (named where a ``configs/learner``
    file holds them), where they are not all on one; None where they are."""
    agents_on: dict[str, list[str]] = {}
    for agent, cell in cells.items():
        for choices in cell["choices"].dropna().unique():
            agents_on.setdefault(learner_choices_label(choices), []).append(label(agent))
    if len(agents_on) < 2:
        return None
    return [{"choices": choices, "agents": agents} for choices, agents in agents_on.items()]


def paper_figures(env: str, max_delay: int, agents) -> dict:
    """The paper's [final return, normalized score] per agent at `max_delay` (None: not given).

    The random-policy and delay-free SAC rows are the same at every Δmax."""
    figures = PAPER["references"].get(env, {}) | PAPER["figures"].get(env, {}).get(max_delay, {})
    return {a: figures.get(PAPER["quoted_as"].get(a, a), [None, None]) for a in agents}


def table_section(table: dict, runs: pd.DataFrame, evaluations: pd.DataFrame, spec: dict,
                  figures: Path) -> dict:
    where = {"env": table["env"], "total_frames": table["frames"]}
    own = agent_runs(runs, table)
    cells = reference_cells(runs, table)
    cells |= {a: select(own, agent=a, delay=table["delay"], **where) for a in table["agents"]}
    references = reference_means(cells)
    paper = paper_figures(table["env"], table["max_delay"], cells)
    rows = [cell_row(a, c, references, paper) for a, c in cells.items()]
    kept = {(k["agent"], k["env"]) for entry in spec.get("superseded", [])
            for k in entry.get("kept", [])}
    for row in rows:
        row["superseded"] = (row["agent"], table["env"]) in kept
    comparisons = []
    # one comparison is counted once in its family: a pair listed on its own is not also
    # taken among "each"
    named = {frozenset((x, y)) for x, y in spec["comparisons"] if y != "each"}
    for x, y in spec["comparisons"]:
        for other in ([a for a in table["agents"] if a != x] if y == "each" else [y]):
            if y == "each" and frozenset((x, other)) in named:
                continue
            if x in cells and other in cells:
                found = compare(cells[x], cells[other], ("final_window", "auc"),
                                (label(x), label(other)), task_of(table))
                if found is not None:
                    stamp(found, paper.get(x, [None])[0], paper.get(other, [None])[0],
                          [cell_choices(cells[a]) for a in (x, other)],
                          code_of(pd.concat([cells[x], cells[other]])))
                    comparisons.append({"x": label(x), "y": label(other), **found})
    found = {"title": table["title"], "slug": table["slug"], "rows": rows,
             "comparisons": comparisons, "max_delay": table["max_delay"],
             "families": families(table["title"], comparisons, ("final_window", "auc")),
             "missing": [label(a) for a, c in cells.items() if c.empty],
             "choices": choices_within(cells),
             "code": code_of(pd.concat([c for c in cells.values() if not c.empty]))
             if any(not c.empty for c in cells.values()) else None,
             "references": table.get("references"),
             "references_choices": ", ".join(sorted(
                 learner_choices_label(c) for c in cells["sac"]["choices"].dropna().unique())),
             "commands": [f"python recipes/train.py -m experiment={e}"
                          for e in table["experiments"]]}
    empty = pd.DataFrame()
    if not (cells.get("conservative_bpql", empty).empty or cells.get("bpql", empty).empty):
        found["identity"] = identity(cells["conservative_bpql"], cells["bpql"])
    written = next((r["written"] for r in rows if r["agent"] == "conservative_bpql"), None)
    if written is not None and written < 0.5:  # the delay warm-up ate most steps
        lengths = json.loads(NOOP_EPISODES.read_text())[table["env"]]
        found["warmup"] = {"written": written, "noop_median": statistics.median(lengths),
                           "noop_min": min(lengths), "noop_max": max(lengths),
                           "noop_episodes": len(lengths),
                           "within": sum(n <= table["max_delay"] for n in lengths) / len(lengths)}
    found["figure"] = figures / f"{table['slug']}.png"
    plot_curves(found["figure"], table["title"], {
        label(a): curve(c, evaluations) for a, c in cells.items() if not c.empty})
    return found


def stamp(found: dict, paper_x: float | None, paper_y: float | None, choices: list[str],
          code: dict) -> None:
    """Writes into each measure of a comparison (:func:`compare`'s ``found``) what its
    verdict row says beside it: the paper's order of the two agents and its sign, the two
    cells' learner choices where they differ (:func:`cell_choices`), their code."""
    order = paper_order(paper_x, paper_y)
    said = {"paper": order,
            "paper_sign": None if order is None else int(np.sign(paper_x - paper_y)),
            "code": code,
            "choices": None if choices[0] == choices[1] else f"X: {choices[0]}; Y: {choices[1]}"}
    for measure in found.values():
        if measure is not None:
            measure |= said


def paper_order(x: float | None, y: float | None) -> str | None:
    """The order of two agents' final returns in the paper (``X above (x vs y)``); None
    where it does not give both."""
    if x is None or y is None:
        return None
    return f"{'X above' if x > y else 'Y above' if x < y else 'equal'} ({x:g} vs {y:g})"


def profile_section(tables: list[dict], runs: pd.DataFrame, figure: Path) -> dict | None:
    """Performance profiles of the normalized final score over Table 1's tasks, for the
    agents with runs on every task (each task cut to the seeds all its agents share)."""
    matrices: dict[str, list[np.ndarray]] = {}
    agents = set.intersection(*[set(t["agents"]) for t in tables]) if tables else set()
    for table in tables:
        where = {"env": table["env"], "total_frames": table["frames"]}
        references = reference_means(reference_cells(runs, table))
        for agent in agents:
            cell = select(runs, agent=agent, delay=table["delay"], **where)
            scores = normalized(cell, references)
            matrices.setdefault(agent, []).append(np.empty(0) if scores is None
                                                  else scores.to_numpy())
    matrices = {a: m for a, m in matrices.items() if all(len(v) for v in m)}
    if not matrices:
        return None
    n = min(len(v) for m in matrices.values() for v in m)
    scores = {label(a): np.stack([v[:n] for v in m], axis=1) for a, m in sorted(matrices.items())}
    taus = np.linspace(-0.1, 1.2, 66)
    profiles, cis = stats.profile(scores, taus)
    plot(figure, "performance profiles", ("normalized score τ", "fraction of runs above τ"),
         {a: {"x": taus, "y": profiles[a], "low": cis[a][0], "high": cis[a][1]}
          for a in scores})
    return {"agents": list(scores), "tasks": [t["title"] for t in tables], "runs_per_task": n,
            "figure": figure,
            "above_half": {a: float(np.interp(0.5, taus, profiles[a])) for a in scores}}


def learner_choices_label(choices: str | None) -> str:
    """The name of a run's learner choices where a ``configs/learner`` file holds them (with
    "α fixed at α₀" where they hold them but for a fixed temperature), else the choices'
    words."""
    fixed = choices is not None and "fixed_alpha=True" in choices
    free = choices.replace("fixed_alpha=True", "fixed_alpha=False") if fixed else choices
    for name, text in LEARNER_CHOICES.items():
        if free == text:
            if not fixed:
                return name
            alpha = re.search(r"alpha_init=(\S+)", choices)[1]
            return f"{name} but α fixed at {alpha} (no temperature loss)"
    return choices or "–"


#: the learner choices' values in words (:func:`choices_in_words`)
CHOICE_WORDS = {"init": {"default": "PyTorch's default initialisation",
                         "orthogonal": "orthogonal initialisation, zero biases"},
                "temperature_loss": {"alpha": "-α (log π + H̄)", "log_alpha": "-log α (log π + H̄)"},
                "update_order": {"joint": "one summed optimiser step",
                                 "sequential": "a critic step, then the actor and α"}}


def choices_in_words(choices: str | None) -> str:
    """A run's learner choices in full: their name (:func:`learner_choices_label`) and each
    choice in words."""
    if choices is None:
        return "–"
    values = dict(word.split("=", 1) for word in choices.split())
    words = {k: CHOICE_WORDS[k].get(values.get(k), f"{k}={values.get(k)}") for k in CHOICE_WORDS}
    alpha = f"α fixed at {values['alpha_init']}" if values.get("fixed_alpha") == "True" else \
        f"α learned from α₀ = {values.get('alpha_init')} by the {words['temperature_loss']} loss"
    return f"{learner_choices_label(choices)}: {words['init']}, {alpha}, {words['update_order']}"


def cell_choices(cell: pd.DataFrame) -> str:
    """The learner choices of a cell's runs, in full (:func:`choices_in_words`)."""
    return "; ".join(sorted({choices_in_words(c) for c in cell["choices"].dropna()})) or "–"


def runs_left_in(spec: dict, cell: dict, runs_left: dict[str, list[tuple]]) -> int:
    """How many of a cell's runs its suite has left to make (``runs_left``: per suite, the
    (agent, env, delay, frames) of each run without a result file)."""
    return runs_left.get(cell["suite"], []).count(
        (cell["agent"], spec["env"], spec["delay"], spec["frames"]))


def apart_cells(spec: dict, runs: pd.DataFrame, runs_left: dict[str, list[tuple]]
                ) -> dict[str, pd.DataFrame]:
    """The ``report.apart`` section's cells, by name. A cell with no run is refused where
    its suite has no run of it left to make (:func:`runs_left_in`)."""
    where = {"env": spec["env"], "delay": spec["delay"], "total_frames": spec["frames"]}
    cells = {name: select(runs, suite=c["suite"], agent=c["agent"], **where)
             for name, c in spec["cells"].items()}
    for name, cell in cells.items():
        suite = spec["cells"][name]["suite"]
        if cell.empty and not runs_left_in(spec, spec["cells"][name], runs_left):
            raise SuiteError(
                f"report.apart.cells.{name}: no result file of the {suite} suite is "
                f"{spec['cells'][name]['agent']} on {spec['env']}, delay {spec['delay']}, "
                f"{spec['frames']} frames, and none of its runs left makes one; allowed: a "
                "cell its suite's runs make")
        recorded = sorted({int(d) for d in cell["max_delay"].dropna()})
        if recorded and recorded != [spec["max_delay"]]:
            raise SuiteError(f"report.apart.max_delay: got {spec['max_delay']}, but the runs "
                             f"of cell {name} record Δmax {recorded}; allowed: {recorded[0]}")
    return cells


def apart_section(spec: dict, cells: dict[str, pd.DataFrame], evaluations: pd.DataFrame,
                  figure: Path, runs_left: dict[str, list[tuple]]) -> dict:
    """Cells of one task side by side (``cells``: :func:`apart_cells`), each comparison one
    pair: the algorithm on one set of learner choices, or the learner choices of one
    algorithm. What differs between a pair's cells (the algorithm, the learner choices, the
    training code) is read from their runs' records."""
    names = {name: f"{label(c['agent'])}, {c['label']}" for name, c in spec["cells"].items()}
    measures = tuple(spec["measures"])
    task = task_of(spec)
    rows = [{"name": names[n], "suite": spec["cells"][n]["suite"], "seeds": c["seed"].tolist(),
             "choices": cell_choices(c), "code": code_of(c),
             **{m: stats.interval(c[m]) for m in measures}}
            for n, c in cells.items() if not c.empty]
    comparisons = []
    for x, y in spec["comparisons"]:
        found = compare(cells[x], cells[y], measures, (names[x], names[y]), task)
        if found is None:
            continue
        choices = [cell_choices(cells[n]) for n in (x, y)]
        code = code_of(pd.concat([cells[x], cells[y]]))
        commits = [set(c for run in cells[n]["commits"] for c in run) for n in (x, y)]
        differs = [what for what, apart in (
            ("the algorithm", set(cells[x]["algo"]) != set(cells[y]["algo"])),
            ("the learner choices", choices[0] != choices[1]),
            ("the training code", commits[0] != commits[1] and code["files"] != 0)) if apart]
        agents = [spec["cells"][n]["agent"] for n in (x, y)]
        paper = paper_figures(spec["env"], spec["max_delay"], agents)
        stamp(found, *((None, None) if agents[0] == agents[1]  # no order within one agent
                       else (paper[agents[0]][0], paper[agents[1]][0])), choices, code)
        comparisons.append({"x": names[x], "y": names[y],
                            "differs": ", ".join(differs) or "nothing recorded", **found})
    plot_curves(figure, f"{spec['title']}, {task}",
                {names[n]: curve(c, evaluations) for n, c in cells.items() if not c.empty})
    return {"title": spec["title"], "task": task, "frames": spec["frames"],
            "measures": list(measures), "rows": rows, "comparisons": comparisons,
            "missing": [{"cell": names[n], "suite": spec["cells"][n]["suite"],
                         "runs_left": runs_left_in(spec, spec["cells"][n], runs_left)}
                        for n, c in cells.items() if c.empty],
            "figure": figure, "suites": sorted({c["suite"] for c in spec["cells"].values()}),
            "families": families(spec["title"], comparisons, measures)}


def ends_early_section(spec: dict, tables: list[dict], runs: pd.DataFrame,
                       suite: str) -> dict:
    """Where episodes end early: per task, the normal agent's normalized final return (the
    last :data:`tidy.FINAL_WINDOW` of training) beside
    the conservative agent's, how long each agent's training episodes last, and the normal
    agent's score (shown, and compared) against its own on the task whose episodes never end
    early (``spec["baseline"]``: its env and step budget), under the row's delays and on the
    same learner choices (from whichever suite holds that cell)."""
    by_slug = {t["slug"]: t for t in tables}
    noop = json.loads(NOOP_EPISODES.read_text())

    def scores(table: dict, agent: str) -> tuple[pd.DataFrame, pd.Series | None]:
        read = table_runs(runs, table, suite)
        cell = select(agent_runs(read, table), agent=agent, env=table["env"],
                      delay=table["delay"], total_frames=table["frames"])
        return cell, normalized(cell, reference_means(reference_cells(read, table)),
                                "final_window")

    baseline = spec["baseline"]
    where = {"env": baseline["env"], "total_frames": baseline["frames"]}

    def on(cells: pd.DataFrame, choices: str | None, home: str | None = None) -> pd.DataFrame:
        """The runs of ``cells`` on ``choices``, from one suite: ``home`` where it holds
        some, else the first suite that does."""
        cells = cells[cells["choices"].isna()] if choices is None else \
            cells[cells["choices"] == choices]
        suites = sorted(cells["suite"].unique(), key=lambda s: (s != home, s))
        return cells[cells["suite"] == suites[0]] if suites else cells

    def baseline_scores(choices: str, delay: str) -> tuple[pd.Series | None, str | None]:
        """The normal agent's normalized scores on the baseline task under ``delay`` on
        ``choices`` and the suite they are from; the references from that suite where it
        has them, else from another (delay-free SAC on the same choices; the random policy)."""
        cell = on(select(runs, agent=spec["agent"], delay=delay, **where), choices)
        if cell.empty:
            return None, None
        home = cell["suite"].iloc[0]
        references = reference_means({
            "random": on(select(runs, agent="random", delay="none", **where), None, home),
            "sac": on(select(runs, agent="sac", delay="none", **where), choices, home)})
        return normalized(cell, references, "final_window"), home

    rows = []
    for slug in spec["tables"]:
        table = by_slug[slug]
        row = {"env": table["env"], "max_delay": table["max_delay"],
               "frames": table["frames"], "noop_median": statistics.median(noop[table["env"]])
               if table["env"] in noop else None}
        cells = {role: scores(table, spec[role]) for role in ("agent", "against")}
        for role, (cell, normal) in cells.items():
            row[role] = {"label": label(spec[role]), "seeds": cell["seed"].tolist(),
                         "normalized": None if normal is None else stats.interval(normal),
                         "episode_length": stats.interval(cell["episode_length"].dropna())}
        longer, shorter = (cells[r][0]["episode_length"].dropna() for r in ("against", "agent"))
        row["longer_episodes"] = _named(stats.improvement(longer.to_numpy(),
                                                           shorter.to_numpy()),
                                        (label(spec["against"]), label(spec["agent"])),
                                        task_of(table))
        agent_cell, normal = cells["agent"]
        choices = agent_cell["choices"].unique()
        row["choices"] = learner_choices_label(choices[0]) if len(choices) == 1 else None
        row["loses_more"], row["baseline_suite"], row["baseline_normalized"] = None, None, None
        if normal is not None and len(choices) == 1:
            theirs, row["baseline_suite"] = baseline_scores(choices[0], table["delay"])
            if theirs is not None:
                row["baseline_normalized"] = stats.interval(theirs)
                row["loses_more"] = _named(
                    stats.improvement(theirs.to_numpy(), normal.to_numpy()),
                    (f"{label(spec['agent'])}, normalized, on {baseline['env']}",
                     f"{label(spec['agent'])}, normalized, on this task"), task_of(table))
        rows.append(row)
    where = SECTIONS["ends_early"]
    found = [family(f"{where} · longer episodes", "episode_length",
                    [r["longer_episodes"] for r in rows]),
             family(f"{where} · {label(spec['agent'])} on {baseline['env']} above this task",
                    "normalized", [r["loses_more"] for r in rows])]
    return {"rows": rows, "agent": label(spec["agent"]), "against": label(spec["against"]),
            "baseline": {"env": baseline["env"], "frames": baseline["frames"]},
            "families": [f for f in found if f is not None]}


def with_auc_until(cell: pd.DataFrame, evaluations: pd.DataFrame, until: int) -> pd.DataFrame:
    """The cell with each run's AUC taken to ``until`` frames."""
    curves = evaluations.groupby("file")
    return cell.assign(auc=[tidy.area_under_curve(curves.get_group(f)["frames"],
                                                  curves.get_group(f)["return"], until)
                            for f in cell["file"]])


def authors_section(specs: list[dict], runs: pd.DataFrame, evaluations: pd.DataFrame,
                    figures: Path) -> dict | None:
    """Our agent beside the authors' code (its anchors files), task by task: the early
    return (every run that reached the end of :data:`tidy.EARLY`), the AUC to the task's
    ``frames`` and the final return (last :data:`tidy.FINAL_WINDOW`; the runs that reached
    ``frames``), each measure one family over the tasks."""
    tasks = []
    for spec in specs:
        ours = select(runs, suite=spec["suite"], agent=spec["agent"], env=spec["env"],
                      delay=spec["delay"])
        anchors = [json.loads((REPO / file).read_text()) for file in spec["anchors"]]
        pieces = [tidy.anchor_frames(a, file, spec["frames"])
                  for a, file in zip(anchors, spec["anchors"], strict=True)]
        theirs = pd.concat([r for r, _ in pieces], ignore_index=True)
        their_curves = pd.concat([c for _, c in pieces], ignore_index=True)
        if ours.empty or theirs.empty:
            continue
        twice = theirs["seed"][theirs["seed"].duplicated()].tolist()
        if twice:
            raise SuiteError(f"report.authors ({spec['env']}): seed(s) {twice} in more than "
                             "one anchors file")
        complete = theirs["reached"] >= spec["frames"]
        theirs.loc[complete, "auc"] = with_auc_until(theirs[complete], their_curves,
                                                     spec["frames"])["auc"]
        ours = with_auc_until(ours, evaluations, spec["frames"])
        measures = tuple(spec["measures"])
        slug = spec["env"].split("-")[0].lower()
        figure = figures / f"authors_{slug}.png"
        plot_curves(figure, f"ours against the authors' code, {spec['env']}", {
            f"{label(spec['agent'])}, {len(ours)} runs": curve(ours, evaluations,
                                                               spec["frames"]),
            f"{label('bpql_authors')}, the {int(complete.sum())} runs that reached "
            f"{spec['frames'] // 1000}k": curve(theirs[complete], their_curves,
                                                spec["frames"])})
        tasks.append({
            "env": spec["env"], "max_delay": spec["max_delay"], "frames": spec["frames"],
            "measures": list(measures),
            **{name: {m: stats.interval(c[m].dropna()) for m in measures}
               for name, c in (("ours", ours), ("theirs", theirs))},
            **{f"{name}_early": {int(s): float(v) for s, v in zip(c["seed"], c["early"],
                                                                  strict=True) if v == v}
               for name, c in (("ours", ours), ("theirs", theirs))},
            "theirs_reached": {int(s): int(r) for s, r in zip(theirs["seed"],
                                                              theirs["reached"], strict=True)},
            "improvement": compare(ours, theirs, measures,
                                   (label(spec["agent"]), label("bpql_authors")),
                                   task_of(spec)),
            "extra_steps": _extra_steps(anchors, spec["max_delay"]),
            "what": anchors[0]["what"], "command": anchors[0]["command"],
            "anchors": spec["anchors"], "figure": figure, "suite": spec["suite"],
            "versions": sorted(ours["versions"].unique()), "code": code_of(ours)})
    if not tasks:
        return None
    return {"tasks": tasks,
            "families": families(SECTIONS["authors"], [t["improvement"] for t in tasks],
                                 ("early", "auc", "final_window"))}


def _extra_steps(anchors: list[dict], delay: int) -> float | None:
    """The share of the authors' code's steps that its delay wrapper adds (``delay`` steps
    after each episode's end, counted as steps), at its evaluation at the end of
    :data:`tidy.EARLY`, mean over runs; None where the anchors record no episode counts."""
    shares = [delay * e["episodes"] / e["frames"] for a in anchors for r in a["runs"]
              for e in r["evaluations"] if e["frames"] == tidy.EARLY[1] and "episodes" in e]
    return float(np.mean(shares)) if shares else None


def ablation_section(spec: dict, runs: pd.DataFrame, main: pd.DataFrame,
                     evaluations: pd.DataFrame, figure: Path) -> dict:
    """BPQL's code's choices, one variant a row, each against the Table 4 choices."""
    frames = spec["frames"]
    cells = {v: select(runs, suite=spec["suite"], agent=f"bpql:{v}") for v in spec["variants"]}
    baseline = next(iter(spec["variants"]))
    if cells[baseline].empty:  # read off Table 1's runs, cut at the ablation's budget
        cells[baseline] = select(main, **spec["baseline"])
    cells = {v: with_auc_until(c, evaluations, frames) for v, c in cells.items()}
    rows = [{"variant": v, "label": spec["variants"][v], "seeds": c["seed"].tolist(),
             "early": stats.interval(c["early"]), "auc": stats.interval(c["auc"]),
             "early_by_seed": c["early"].round(0).tolist(),
             "against_baseline": None if v == baseline else compare(
                 c, cells[baseline], ("early", "auc"),
                 (f"BPQL, {spec['variants'][v]}", f"BPQL, {spec['variants'][baseline]}"),
                 f"{spec['baseline']['env']}, Δ 5")}
            for v, c in cells.items() if not c.empty]
    plot_curves(figure, "BPQL's code's choices (constant delay 5)", {
        spec["variants"][v]: curve(c, evaluations, frames) for v, c in cells.items()
        if not c.empty})
    return {"rows": rows, "frames": frames, "figure": figure,
            "families": families(SECTIONS["ablation"], [r["against_baseline"] for r in rows],
                                 ("early", "auc"))}


def rerun_section(spec: dict, tables: list[dict], runs: pd.DataFrame,
                  main: pd.DataFrame) -> dict:
    """Table 1's cells on the library's defaults against the same cells on Table 4's
    choices, at the seeds both hold."""
    table = next(t for t in tables if t["slug"] == spec["table"])
    rows = []
    for agent in ["sac", *table["agents"]]:
        where = {"agent": agent, "env": table["env"], "total_frames": table["frames"],
                 "delay": "none" if agent == "sac" else table["delay"]}
        new = select(runs, suite=spec["suite"], **where)
        old = select(main, **where)
        old = old[old["seed"].isin(set(new["seed"]))]
        if new.empty:
            continue
        rows.append({"label": label(agent), "seeds": new["seed"].tolist(),
                     **{f"{m}_{w}": stats.interval(c[m]) for m in ("final", "auc", "early")
                        for w, c in (("new", new), ("old", old))},
                     "new_against_old": compare(
                         new, old, ("auc", "early"), (f"{label(agent)}, the library's "
                                                      "defaults", f"{label(agent)}, Table 4's"),
                         task_of(table))})
    new = {a: select(runs, suite=spec["suite"], agent=a, env=table["env"])
           for a in ("conservative_bpql", "bpql")}
    return {"rows": rows, "identity": None if any(c.empty for c in new.values())
            else identity(new["conservative_bpql"], new["bpql"]),
            "families": families(SECTIONS["rerun"], [r["new_against_old"] for r in rows],
                                 ("auc", "early"))}


def fig3_section(spec: dict, runs: pd.DataFrame, figure: Path) -> dict:
    """Figure 3: final returns (the last :data:`tidy.FINAL_WINDOW` of training) under
    Poisson(μ) delays, each agent over its first μ's."""
    from torchrl_delay.delays import TruncatedPoissonDelay

    cap = spec["max_delay"]

    def cell(agent: str, delay: str) -> pd.DataFrame:
        return select(runs, agent=agent, env=spec["env"], delay=delay,
                      total_frames=spec["frames"])

    cells = {(a, r): cell(a, f"poisson{float(r)}-max{cap}") for a in spec["agents"]
             for r in spec["rates"]}
    first = spec["rates"][0]
    rows = [{"rate": r, "truncated_mean": TruncatedPoissonDelay(r, cap).mean,
             **{a: {"label": label(a),
                    "final_window": stats.interval(cells[a, r]["final_window"]),
                    "ratio": (cells[a, r]["final_window"].mean()
                              / cells[a, first]["final_window"].mean())
                    if not (cells[a, r].empty or cells[a, first].empty) else None,
                    "against_first": None if r == first or a == spec["agents"][0] else
                    compare(cells[a, r], cells[a, first], ("final_window",),
                            (f"{label(a)}, μ {r:g}", f"{label(a)}, μ {first:g}"),
                            f"{spec['env']}, Poisson, Δ {cap}")}
                for a in spec["agents"]}} for r in spec["rates"]]
    conservative = spec["agents"][0]
    same = [identity(cells[conservative, first], cells[conservative, r])
            for r in spec["rates"][1:]]
    same.append(identity(cells[conservative, first], cell(conservative, spec["table1_delay"])))
    plot(figure, "Figure 3", (f"Poisson rate μ (Δmax = {cap})",
                              f"final return / final return at μ = {first:g}"),
         {label(a): {"x": spec["rates"], "y": [row[a]["ratio"] for row in rows]}
          for a in spec["agents"]})
    return {"rows": rows, "agents": [label(a) for a in spec["agents"]],
            "agent_keys": spec["agents"],
            "families": [f for a in spec["agents"][1:] for f in families(
                f"{SECTIONS['fig3']} · {label(a)}", [row[a]["against_first"] for row in rows],
                ("final_window",))],
            "identity": {"compared": sum(s["shared"] for s in same),
                         "identical": sum(s["identical"] for s in same)},
            "figure": figure, "command": f"python recipes/train.py -m experiment="
                                         f"{spec['experiment']}"}


def quantile_section(spec: dict, runs: pd.DataFrame) -> dict:
    """Appendix A.2: pseudo-maxima at quantiles of a long-tailed delay against the cap."""
    from torchrl_delay.delays import LogNormalDelay

    process = LogNormalDelay(**spec["process"])
    variants = [("cap", "conservative_bpql", process.max_delay)] + [
        (q, f"conservative_bpql_q{q}", process.quantile(q)) for q in spec["quantiles"]]
    cells = {a: select(runs, agent=a, env=spec["env"], delay=spec["delay"],
                       total_frames=spec["frames"]) for _, a, _ in variants}
    cap = cells["conservative_bpql"]
    rows = []
    for quantile, agent, delta in variants:
        cell = cells[agent]
        decisions = cell["frames"] * cell["written"]
        rows.append({"quantile": quantile, "delta": int(delta), "seeds": cell["seed"].tolist(),
                     "label": "the cap" if quantile == "cap" else f"{quantile} quantile",
                     "final": stats.interval(cell["final"]), "auc": stats.interval(cell["auc"]),
                     "late": float((cell["late_states"] / decisions.clip(lower=1)).mean())
                     if not cell.empty else None,
                     "written": float(cell["written"].mean()) if not cell.empty else None,
                     "against_cap": None if agent == "conservative_bpql" else compare(
                         cell, cap, ("auc",), (f"Δ at the {quantile} quantile", "Δ at the cap"),
                         f"{spec['env']}, log-normal")})
    return {"rows": rows, "process": spec["process"],
            "families": families(SECTIONS["quantile"], [r["against_cap"] for r in rows],
                                 ("auc",)),
            "commands": [f"python recipes/train.py -m experiment={e}"
                         for e in spec["experiments"]]}


def superseded_section(entry: dict, runs: pd.DataFrame, main: pd.DataFrame) -> dict:
    """Superseded variants of an agent beside the current agent's cells."""
    old = runs[runs["suite"] == entry["root"]]
    rows = []
    for key, before in old.groupby(["agent", "env", "delay", "total_frames"]):
        now = select(main, **dict(zip(
            ("agent", "env", "delay", "total_frames"), key, strict=True)))
        rows.append({"cell": f"{label(key[0])}, {key[1]}, {key[2]}, {key[3] // 1000}k",
                     "seeds": f"{len(before)} / {len(now)}",
                     **{f"{m}_{w}": stats.interval(c[m]) for m in ("final", "auc")
                        for w, c in (("superseded", before), ("current", now))},
                     "current_against_superseded": compare(
                         now, before, ("auc",), (f"{label(key[0])}, current", "superseded"),
                         f"{key[1]}, {key[2]}")})
    return {"reason": " ".join(entry["reason"].split()), "rows": rows,
            "families": families(f"{SECTIONS['superseded']} ({entry['root']})",
                                 [r["current_against_superseded"] for r in rows], ("auc",))}


def ran_together(a: dict | None, b: dict | None) -> bool:
    """Whether two runs ran side by side, each beside the other alone, from their first step
    (the sweep's ``queue`` entries)."""
    return bool(a and b and a.get("beside") == [b["job"]] and b.get("beside") == [a["job"]]
                and a["started_at_frames"] == 0 and b["started_at_frames"] == 0)


def wall_clock_section(tables: list[dict], runs: pd.DataFrame) -> dict:
    """Figure 5: conservative-BPQL's wall clock over BPQL's, for the pairs that ran
    together (one machine, one moment)."""
    pairs = []
    for table in tables:
        where = {"env": table["env"], "delay": table["delay"], "total_frames": table["frames"]}
        a = select(runs, agent="bpql", **where).set_index("seed")
        b = select(runs, agent="conservative_bpql", **where).set_index("seed")
        for seed in sorted(set(a.index) & set(b.index)):
            pairs.append({"env": table["env"], "delay": table["delay"], "seed": int(seed),
                          "bpql_s": a.loc[seed, "wall_clock_s"],
                          "conservative_s": b.loc[seed, "wall_clock_s"],
                          "ratio": b.loc[seed, "wall_clock_s"] / a.loc[seed, "wall_clock_s"],
                          "together": ran_together(a.loc[seed, "queue"], b.loc[seed, "queue"])})
    together = [p["ratio"] for p in pairs if p["together"]]
    return {"pairs": pairs, "together": together and {
        "median": statistics.median(together), "min": min(together), "max": max(together),
        "pairs": len(together)}}


def cost_section(runs: pd.DataFrame, protocol: dict) -> dict:
    """Measured speeds per kind and env, and the paper's protocol at the SAC family's."""
    learning = runs[(runs["loss"] != "none") & (runs["process_seeds"] == 1)]
    learning = learning.assign(kind=learning["loss"].map(job_kind))
    speeds = learning.groupby(["kind", "env"])["rate"].agg(["median", "min", "max", "count"])
    found = {"speeds": speeds.reset_index().to_dict("records")}
    sac = speeds.loc["learning"]["median"] if "learning" in speeds.index else None
    if sac is not None:
        count = protocol["tasks"] * (protocol["delayed_agents"] * protocol["max_delays"]
                                     + protocol["references"]) * protocol["seeds"]
        hours = 1e6 / sac.min() / 3600
        found["protocol"] = {**protocol, "runs": count, "rate": sac.min(), "hours": hours,
                             "days_on_two_cores": count * hours / 2 / 24}
    return found


def remaining_section(suite: str | Path, results: Path) -> dict:
    """The suite's runs without a result file, as the sweep would run them (the suite's
    ``seeds_per_process``), costed at the committed runs' speeds (``suites.estimate_s``:
    the frames a run folder's checkpoint has not done yet, at the speed measured for
    processes of that many seeds)."""
    path = suite_path(suite)
    results_root = results / path.stem
    rates = measured_rates(results_root)
    stack = suite_seeds_per_process(path)
    experiments, cells = [], []
    for name, only, jobs in load_suite(path):
        left = [job for job in jobs if not (results_root / "runs" / job.run_dir.relative_to(
            job.runs_root)).with_suffix(".json").exists()]
        if left:
            units = processes(left, stack)
            name = entry_label(name, only)
            cells += [(job.agent, job.env_id, job.delay, job.frames) for job in left]
            experiments.append({"name": name, "runs": len(left), "processes": len(units),
                                "seeds_per_process": max(map(len, units)),
                                "core_hours": sum(estimate_s(u, rates) for u in units) / 3600,
                                "suite": path.stem})
    return {"suite": path.stem, "file": _shown_path(path), "cells": cells,
            "core_hours": sum(e["core_hours"] for e in experiments),
            "experiments": experiments}


def locked_versions(path: Path = LOCK) -> str:
    """The lock's versions of the packages result files record, as ``tidy`` writes them."""
    pins = {"torch": TORCH_PIN}
    for line in path.read_text().splitlines():
        name, _, version = line.partition("==")
        if version and name.strip().lower() in VERSIONED:
            pins[name.strip().lower()] = version.split()[0].rstrip("\\").strip()
    return ", ".join(f"{n} {pins[n]}" for n in VERSIONED if n in pins)


def versions_section(runs: pd.DataFrame) -> dict:
    lock = locked_versions()
    counts = runs["versions"].value_counts().to_dict()
    return {"lock": lock, "on_lock": counts.pop(lock, 0),
            "unrecorded": counts.pop("not recorded", 0), "others": counts,
            "cpus": runs["cpu"].fillna("not recorded").value_counts().to_dict()}


SECTIONS = {"authors": "Against the authors' BPQL code",
            "ablation": "BPQL's code's choices", "rerun": "Table 1 on the library's defaults",
            "fig3": "Figure 3", "quantile": "Quantile cut-off",
            "superseded": "Superseded variants", "ends_early": "Where episodes end early"}
#: the windowed final return, as the report names it
WINDOW = f"last {100 * float(tidy.FINAL_WINDOW):g} %"
MEASURES = {"final_window": f"final return ({WINDOW})", "auc": "AUC",
            "early": "early return", "episode_length": "steps per training episode",
            "normalized": f"normalized final return ({WINDOW})"}


def comparisons_families(found: Any) -> list[dict]:
    """The families a section's findings hold (their ``families`` keys), in order."""
    if isinstance(found, list):
        return [f for item in found for f in comparisons_families(item)]
    return list(found.get("families", [])) if isinstance(found, dict) else []


def comparisons_in(found: Any) -> list[dict]:
    """Every comparison (a dict with an exact p-value) in the findings."""
    if isinstance(found, list):
        return [c for item in found for c in comparisons_in(item)]
    if not isinstance(found, dict):
        return []
    if "p_value" in found:
        return [found]
    return [c for value in found.values() for c in comparisons_in(value)]


def verdicts(comparisons: list[dict]) -> dict:
    """The summary at the report's top: every decided comparison, and every comparison with
    the authors' code, decided or not; the count of the others."""
    shown = [c for c in comparisons if c["verdict"] in (stats.BETTER, stats.WORSE)
             or c["where"] == SECTIONS["authors"]]
    shown.sort(key=lambda c: (c["where"] != SECTIONS["authors"], c["verdict"] != stats.WORSE))
    notes: list[str] = []
    opposite = {stats.WORSE: 1, stats.BETTER: -1}  # the paper's order a verdict reverses
    for c in shown:
        c["contradicts"] = c.get("paper_sign") is not None and \
            c["paper_sign"] == opposite.get(c["verdict"])
        if c.get("choices"):
            if c["choices"] not in notes:
                notes.append(c["choices"])
            c["choices_note"] = notes.index(c["choices"]) + 1
    return {"shown": shown, "others": len(comparisons) - len(shown), "notes": notes,
            "better": sum(c["verdict"] == stats.BETTER for c in comparisons),
            "worse": sum(c["verdict"] == stats.WORSE for c in comparisons),
            "all": len(comparisons)}


def flags(problems: list[tidy.Problem]) -> list[dict]:
    """The problems by kind (:data:`tidy.KINDS`); the files of one folder that a
    description fits alike are one entry (``folder/seed{0,1,2}.json``)."""
    found = []
    for kind in tidy.KINDS:
        entries, grouped, count = [], {}, 0
        for problem in (p for p in problems if p.kind == kind):
            files = problem.file.split(", ")
            count += len(files)
            if len(files) > 1:  # one problem of several files
                entries.append({"files": problem.file, "what": problem.what})
            else:
                path = Path(problem.file)
                grouped.setdefault((path.parent.as_posix(), problem.what), []).append(path.stem)
        entries += [{"files": _files(folder, stems), "what": what}
                    for (folder, what), stems in grouped.items()]
        if entries:
            found.append({"kind": kind, "files": count, "entries": entries})
    return found


def _files(folder: str, stems: list[str]) -> str:
    """``folder/seed{0,1}.json`` of the result files ``stems`` of one folder."""
    stems = sorted(stems, key=lambda s: (len(s), s))
    if len(stems) == 1:
        return f"{folder}/{stems[0]}.json"
    if all(s.startswith("seed") for s in stems):
        return f"{folder}/seed{{{','.join(s.removeprefix('seed') for s in stems)}}}.json"
    return f"{folder}/{{{','.join(stems)}}}.json"


def smallest_p_values(families: list[dict], alpha: float = stats.ALPHA) -> list[dict]:
    """At each run count the families hold: the smallest p-value the exact test can reach,
    and the largest family in which a comparison at that count can be decided (Holm
    multiplies the smallest p-value by the family's size)."""
    runs = sorted({tuple(r) for f in families for r in f["runs"]})
    return [{"runs": list(r), "p": stats.smallest_p_value(*r),
             "largest_family": math.floor(alpha / stats.smallest_p_value(*r) + 1e-9)}
            for r in runs]


def window_evaluations(runs: pd.DataFrame) -> list[dict]:
    """Per step budget of the runs, the evaluations the windowed final return averages."""
    found = []
    for total, cell in runs.groupby("total_frames"):
        expected = cell["expected_evaluations"].iloc[0]
        inside = [f for f in expected if f > (1 - tidy.FINAL_WINDOW) * total] or expected[-1:]
        found.append({"frames": int(total), "evaluations": [int(f) for f in inside]})
    return found


APART_KEYS = ("title", "env", "max_delay", "delay", "frames", "measures", "cells",
              "comparisons")
APART_MEASURES = ("early", "auc", "final_window")
CELL_KEYS = ("suite", "agent", "label")


def check_apart_spec(apart: Any, own: str) -> None:
    """Refuses a ``report.apart`` section that :func:`apart_section` cannot read, in one
    line (:class:`SuiteError`): its keys, each cell's (its suite: a suite file's name, or
    ``own``, the report's own suite), the measures, and the comparisons (pairs of two
    distinct cells, each pair once in either order)."""
    def refuse(where: str, got: Any, allowed: str) -> None:
        raise SuiteError(f"report.apart{where}: got {got!r}; allowed: {allowed}")

    if not isinstance(apart, dict):
        refuse("", apart, f"a mapping with {', '.join(APART_KEYS)} (see "
                          "configs/benchmark/cpu_scale.yaml)")
    if set(apart) != set(APART_KEYS):
        refuse("", sorted(apart), f"exactly the keys {', '.join(APART_KEYS)}")
    for key in ("title", "env", "delay"):
        if not isinstance(apart[key], str) or not apart[key].strip() or "\n" in apart[key]:
            refuse(f".{key}", apart[key], "a non-empty string on one line")
    for key in ("max_delay", "frames"):
        if isinstance(apart[key], bool) or not isinstance(apart[key], int) or apart[key] < 1:
            refuse(f".{key}", apart[key], "a positive integer")
    measures = apart["measures"]
    if not isinstance(measures, list) or not measures \
            or not all(isinstance(m, str) and m in APART_MEASURES for m in measures) \
            or len(set(measures)) < len(measures):
        refuse(".measures", measures, f"a list of distinct measures among "
                                      f"{', '.join(APART_MEASURES)}")
    cells = apart["cells"]
    if not isinstance(cells, dict) or len(cells) < 2 \
            or not all(isinstance(n, str) for n in cells):
        refuse(".cells", cells, "a mapping of two cells or more, name: {suite, agent, label}, "
                                "each name a string")
    seen_cells: dict[tuple, str] = {}
    for name, cell in cells.items():
        if not isinstance(cell, dict) or set(cell) != set(CELL_KEYS) or not all(
                isinstance(v, str) and v.strip() and not set(v) & set("|\n")
                for v in cell.values()):
            refuse(f".cells.{name}", cell, f"a mapping of {', '.join(CELL_KEYS)} to non-empty "
                                           "strings without '|' or line breaks")
        key = (cell["suite"], cell["agent"])
        if key in seen_cells:
            refuse(f".cells.{name}", cell, f"a cell other than {seen_cells[key]}'s (the same "
                                           "suite and agent)")
        seen_cells[key] = name
        if cell["suite"] not in {*suite_names(), own}:
            refuse(f".cells.{name}.suite", cell["suite"], f"{', '.join(suite_names())} "
                                                          f"(configs/benchmark/*.yaml) or {own}")
    pairs = apart["comparisons"]
    if not isinstance(pairs, list) or not pairs:
        refuse(".comparisons", pairs, "a list of pairs [X, Y] of cells")
    seen: set[frozenset] = set()
    for pair in pairs:
        if not (isinstance(pair, list) and len(pair) == 2
                and all(isinstance(n, str) and n in cells for n in pair)
                and pair[0] != pair[1] and frozenset(pair) not in seen):
            refuse(".comparisons", pair, f"a pair [X, Y] of two distinct cells of "
                   f"{', '.join(cells)}, each pair once in either order")
        seen.add(frozenset(pair))


def check_report_spec(spec: dict, own: str) -> None:
    """Refuses a report section that lacks what every report reads, or whose anchors files
    are missing, in one line (:class:`SuiteError`), before any result is read."""
    if not isinstance(spec, dict):
        raise SuiteError(f"report: got {spec!r}; allowed: a mapping with tables and "
                         "comparisons (see configs/benchmark/cpu_scale.yaml)")
    for key in ("tables", "comparisons"):
        if not isinstance(spec.get(key), list) or not spec[key]:
            raise SuiteError(f"report.{key}: got {spec.get(key)!r}; allowed: a non-empty "
                             "list (see configs/benchmark/cpu_scale.yaml)")
    if "apart" in spec:
        check_apart_spec(spec["apart"], own)
    for task in spec.get("authors", []):
        missing = [file for file in task.get("anchors", []) if not (REPO / file).is_file()]
        if missing:
            found = sorted(p.relative_to(REPO).as_posix() for p in
                           (RESULTS / "anchors").glob("*.json"))
            raise SuiteError(f"report.authors ({task.get('env')}): anchors file(s) {missing} "
                             f"do not exist; allowed: paths from the repository's root, such "
                             f"as {', '.join(found) or 'none here'}")


def build(suite: str | Path = "cpu_scale", results: Path = RESULTS,
          output: Path = REPO) -> dict:
    """Computes every section, writes ``BENCHMARKS.json`` and ``BENCHMARKS.md`` into
    ``output`` and the figures under ``results/<suite>/plots``; returns the findings.
    ``suite``: a suite's name or its file's path."""
    spec = report_spec(suite)
    own = suite_path(suite).stem
    check_report_spec(spec, own)
    others = sorted({t["suite"] for t in spec["tables"] if "suite" in t}
                    | {c["suite"] for c in spec.get("apart", {}).get("cells", {}).values()}
                    - {own})
    remaining = [remaining_section(s, results) for s in [suite, *others]]
    suite = own
    roots = {s: results / s for s in [suite, *others]}
    for key in ("ablation", "rerun"):
        if key in spec:
            roots[spec[key]["suite"]] = results / spec[key]["suite"]
    roots |= {a["suite"]: results / a["suite"] for a in spec.get("authors", [])}
    roots |= {c["suite"]: results / c["suite"]
              for c in spec.get("apart", {}).get("cells", {}).values()}
    roots |= {s["root"]: results / s["root"] for s in spec.get("superseded", [])}
    roots |= {t["references"]: results / t["references"] for t in spec["tables"]
              if "references" in t}
    runs, evaluations, problems = tidy.load(roots)
    runs_left = {r["suite"]: r.pop("cells") for r in remaining}
    # refuses a cell no run makes before anything is written
    apart = apart_cells(spec["apart"], runs, runs_left) if "apart" in spec else None
    figures = results / suite / "plots"
    main = runs[runs["suite"] == suite]
    found: dict[str, Any] = {"suite": suite, "runs": len(main),
                             "results": _shown_path(results),
                             "reps": stats.REPS, "curve_reps": stats.CURVE_REPS,
                             "alpha": stats.ALPHA, "early": list(tidy.EARLY),
                             "comparisons": [[label(x), "each other agent of the block"
                                              if y == "each" else label(y)]
                                             for x, y in spec["comparisons"]],
                             "final_window": {"share": float(tidy.FINAL_WINDOW),
                                              "budgets": window_evaluations(runs)},
                             "problems": [vars(p) for p in problems]}
    found["tables"] = [table_section(t, table_runs(runs, t, suite), evaluations, spec, figures)
                       for t in spec["tables"]]
    table1 = [t for t in spec["tables"] if "suite" not in t]
    counts = sorted({len(r["seeds"]) for t in found["tables"] for r in t["rows"] if r["seeds"]})
    found["seeds_per_cell"] = sorted({counts[0], counts[-1]}) if counts else [0]
    found["profile"] = profile_section(table1, main, figures / "profile.png")
    if "authors" in spec:
        found["authors"] = authors_section(spec["authors"], runs, evaluations, figures)
    if "ablation" in spec:
        found["ablation"] = ablation_section(spec["ablation"], runs, main, evaluations,
                                             figures / "ablation.png")
    if "rerun" in spec:
        found["rerun"] = rerun_section(spec["rerun"], spec["tables"], runs, main)
    if "fig3" in spec:
        found["fig3"] = fig3_section(spec["fig3"], main, figures / "fig3.png")
    if "quantile" in spec:
        found["quantile"] = quantile_section(spec["quantile"], main)
    if "apart" in spec:
        found["apart"] = apart_section(spec["apart"], apart, evaluations,
                                       figures / "apart.png", runs_left)
    if "ends_early" in spec:
        found["ends_early"] = ends_early_section(spec["ends_early"], spec["tables"], runs, suite)
    found["superseded"] = [superseded_section(s, runs, main)
                           for s in spec.get("superseded", [])]
    found["wall_clock"] = wall_clock_section(table1, main)
    found["cost"] = cost_section(main, spec["protocol"]) if "protocol" in spec else None
    found["remaining"] = {"core_hours": sum(r["core_hours"] for r in remaining),
                          "experiments": [e for r in remaining for e in r["experiments"]],
                          "suites": [r["file"] for r in remaining if r["experiments"]]}
    found["versions"] = versions_section(runs)
    found["families"] = [f for k in ("tables", "apart", *SECTIONS) if found.get(k)
                         for f in comparisons_families(found[k])]
    undecided = [c for c in comparisons_in(found) if "verdict" not in c]
    if undecided:
        raise RuntimeError(f"{len(undecided)} comparison(s) in no family: {undecided[:2]}")
    found["smallest_p"] = smallest_p_values(found["families"])
    found["verdicts"] = verdicts(comparisons_in(found))
    found["flags"] = flags(problems)
    found["left_out"] = next((g["files"] for g in found["flags"] if g["kind"] == tidy.LEFT_OUT),
                             0)
    found["other_results"] = list(result_tables(output, speed=False).values())
    found = json.loads(json.dumps(found, default=lambda v: _jsonable(v, output)))
    output.mkdir(parents=True, exist_ok=True)
    (output / "BENCHMARKS.json").write_text(json.dumps(found, indent=1) + "\n")
    render(found, output)
    write_speed(output)
    return found


#: the speed benchmarks' result files (``benchmarks/results/<name>.md``), which
#: ``docs/speed.md`` shows (``speed.md.j2`` places each); the report shows the others
SPEED_RESULTS = ("transform_overhead", "transform_overhead_16envs",
                 "side_by_side_transform_overhead", "train_throughput",
                 "side_by_side_train_throughput", "train_throughput_seeds", "update_order_cost",
                 "update_cost", "dcac_chain", "dcac_seeds", "stored_bytes", "same_training")


def result_tables(output: Path, speed: bool) -> dict[str, dict]:
    """The benchmarks' Markdown results (``benchmarks/results/*.md``), their image links
    made relative to ``output``: those of :data:`SPEED_RESULTS`, or the others."""
    return {p.stem: {"path": str(p.relative_to(REPO)), "text": _relinked(p, output)}
            for p in sorted((REPO / "benchmarks" / "results").glob("*.md"))
            if (p.stem in SPEED_RESULTS) == speed}


def write_speed(output: Path = REPO) -> None:
    """``output/docs/speed.md``: the speed benchmarks' Markdown tables
    (:data:`SPEED_RESULTS`, as their scripts wrote them), each under what it measures."""
    docs = output / "docs"
    tables = result_tables(docs, speed=True)
    docs.mkdir(parents=True, exist_ok=True)
    (docs / "speed.md").write_text(_environment().get_template("speed.md.j2").render(
        tables=tables))


def _environment() -> jinja2.Environment:
    environment = jinja2.Environment(loader=jinja2.FileSystemLoader(HERE),
                                     undefined=jinja2.StrictUndefined, trim_blocks=True,
                                     lstrip_blocks=True, keep_trailing_newline=True)
    environment.filters.update(num=_num, ival=_ival, pi=_pi, p_ci=_p_ci, label=label,
                               pvalue=_p)
    environment.tests["mixed"] = mixed_code
    return environment


def mixed_code(code: dict) -> bool:
    """Whether runs trained on code that differs (or is unknown in part):
    :func:`code_of`'s record."""
    return bool((code["commits"] > 1 and code["files"] != 0) or code["unknown_first"])


def render(found: dict, output: Path = REPO) -> None:
    """Fills the template with the findings into ``output/BENCHMARKS.md``."""
    (output / "BENCHMARKS.md").write_text(
        _environment().get_template("report.md.j2").render(f=found))


def _relinked(path: Path, output: Path) -> str:
    """A benchmark's Markdown (its links are from its own folder), with its image links
    made relative to ``output`` and its headings three levels down (under the page's)."""
    text = re.sub(r"(!\[[^\]]*\]\()([^)]+)\)",
                  lambda m: f"{m[1]}"
                  f"{Path(os.path.relpath(path.parent / m[2], output)).as_posix()})",
                  path.read_text().strip())
    return re.sub(r"^(#{1,3}) ", lambda m: "#" * (len(m[1]) + 3) + " ", text, flags=re.M)


def _shown_path(path: Path) -> str:
    """A path as the report names it: from the repository's root where it lies inside."""
    path = path.resolve()
    return path.relative_to(REPO).as_posix() if path.is_relative_to(REPO) else str(path)


def _jsonable(value: Any, output: Path) -> Any:
    if isinstance(value, Path):  # a figure: its link from the report's folder
        return Path(os.path.relpath(value, output)).as_posix()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON: {value!r}")


def _num(value: float | None, digits: int = 1) -> str:
    return "–" if value is None or value != value else f"{value:,.{digits}f}".replace(",", " ")


def _ival(found: dict | None, key: str = "iqm", digits: int = 1) -> str:
    """``IQM [low, high]`` of an interval (``key`` "mean" for the mean)."""
    if found is None:
        return "–"
    low, high = found[f"{key}_ci"]
    if found["n"] == 1:
        return f"{_num(found[key], digits)} (1 run)"
    return f"{_num(found[key], digits)} [{_num(low, digits)}, {_num(high, digits)}]"


def _p(value: float) -> str:
    """A p-value: three decimals, or two significant digits below 0.01."""
    return f"{value:.3f}" if value >= 0.01 else f"{value:.2g}"


def _pi(found: dict | None) -> str:
    """``0.83 [0.61, 1.00], Holm p 0.048, better`` of a probability of improvement: P(X > Y)
    with its CI, the Holm-adjusted p-value of the exact test and the verdict."""
    if found is None:
        return "–"
    return f"{_p_ci(found)}, Holm p {_p(found['p_holm'])}, {found['verdict']}"


def _p_ci(found: dict) -> str:
    """``P [low, high]`` of a probability of improvement; no interval where a side holds one
    run (the bootstrap cannot resample it)."""
    if min(found["n"]) < 2:
        return f"{found['p']:.2f} (one run on a side: no interval)"
    return f"{found['p']:.2f} [{found['ci'][0]:.2f}, {found['ci'][1]:.2f}]"


def plot(path: Path, title: str, axes: tuple[str, str], lines: dict[str, dict]) -> None:
    """One line per entry (``x``, ``y``, optionally a ``low``..``high`` band), saved to
    ``path``; a note where nothing was drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(6.4, 4.0))
    for name, line in lines.items():
        points = [(x, y) for x, y in zip(line["x"], line["y"], strict=True) if y is not None]
        if points:
            axis.plot(*zip(*points, strict=True), label=name, marker="o" if len(points) < 8
                      else None)
            if "low" in line:
                axis.fill_between(line["x"], line["low"], line["high"], alpha=0.2)
    if axis.lines:
        axis.legend(fontsize=7)
    else:
        axis.text(0.5, 0.5, "no finished runs yet", ha="center", transform=axis.transAxes)
    axis.set(xlabel=axes[0], ylabel=axes[1])
    axis.set_title(title, fontsize=9)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=100)
    plt.close(figure)


def plot_curves(path: Path, title: str, curves: dict[str, dict]) -> None:
    """IQM learning curves with their 95 % CI bands."""
    plot(path, title, ("environment steps", "evaluation return (IQM, 95 % CI)"),
         {name: {"x": c["frames"], "y": c["iqm"], "low": c["low"], "high": c["high"]}
          for name, c in curves.items()})


def _report_problem(path: Path) -> str | None:
    """Why a suite file has no report section to read (None: it has one)."""
    if not path.is_file():
        return "no such file"
    try:
        text = OmegaConf.load(path)
    except Exception as error:
        return f"not readable as YAML ({type(error).__name__})"
    return None if isinstance(text, DictConfig) and "report" in text else \
        "a suite file with no report section"


def report_suites() -> list[str]:
    """The suites (``configs/benchmark/*.yaml``) that have a report section."""
    return sorted(p.stem for p in (REPO / "configs" / "benchmark").glob("*.yaml")
                  if _report_problem(p) is None)


def _folder(parser: argparse.ArgumentParser, flag: str, raw: str, exists: bool) -> Path:
    """The folder ``raw`` names; refuses an empty path, or one that is or lies under a file
    (``exists``: it must be a folder already)."""
    path = Path(raw)
    if not raw.strip():
        parser.error(f"{flag}: got an empty path; allowed: a folder")
    if any(p.is_file() for p in (path, *path.parents)):
        parser.error(f"{flag}: got {raw!r}, a file or a path under one; allowed: a folder")
    if exists and not path.is_dir():
        parser.error(f"{flag}: got {raw!r}, not a folder; allowed: a folder of suites' "
                     f"result files, such as {RESULTS.relative_to(REPO)}")
    return path


def main() -> int:
    parser = OneLineParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--suite", default="cpu_scale",
                        help="configs/benchmark/<suite>.yaml, or a suite file's path")
    parser.add_argument("--results", default=str(RESULTS),
                        help="the result files' root: each suite's runs are read from "
                             "RESULTS/<suite file's name>/runs (default: %(default)s)")
    parser.add_argument("--output", default=str(REPO),
                        help="where BENCHMARKS.md, BENCHMARKS.json and docs/speed.md are "
                             "written (default: the repository's root); the figures go under "
                             "RESULTS/<suite>/plots")
    parser.add_argument("--render", action="store_true",
                        help="only fill the template from OUTPUT/BENCHMARKS.json")
    args = parser.parse_args()
    reporting = report_suites()
    try:
        path = suite_path(args.suite)
    except SuiteError:
        path = None
    problem = "" if path is None else _report_problem(path)
    if problem is not None:
        parser.error(f"--suite: got {args.suite!r}{', ' + problem if problem else ''}; "
                     f"allowed: {', '.join(reporting)} (configs/benchmark/*.yaml with a report "
                     "section) or the path of such a file")
    results = _folder(parser, "--results", args.results, exists=True)
    output = _folder(parser, "--output", args.output, exists=False)
    if args.render:
        try:
            render(json.loads((output / "BENCHMARKS.json").read_text()), output)
        except (OSError, ValueError, jinja2.TemplateError) as error:
            parser.error(f"--render: {output / 'BENCHMARKS.json'} cannot be rendered "
                         f"({type(error).__name__}); allowed: an --output folder that holds "
                         "the BENCHMARKS.json this script wrote")
        write_speed(output)
        return 0
    try:
        found = build(args.suite, results, output)
    except SuiteError as error:
        parser.error(f"--suite: {error}")
    print(f"wrote BENCHMARKS.md and BENCHMARKS.json in {output} ({found['runs']} runs, "
          f"{len(found['problems'])} problems)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Text a user reads speaks of the library and its results, not of how it was built.

README, BENCHMARKS.md, the docs, the configs, the package, the recipes and the benchmarks'
code may name machines and versions; they may not name issue numbers, work sessions, days of
work, commits as dates of measurements, or who did what, nor tell how the code changed
("Before, ...", "is now shared", "the old fast path", "were moved"). A commit hash appears only
in what the run records generate (the report's provenance lines, the same-training table):
hand-written text says which runs ran on which code by counting what differs, not by hashes.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: what a user reads: (folder or file, suffixes)
READ = [("README.md", None), ("BENCHMARKS.md", None), ("docs", None), ("configs", None),
        ("torchrl_delay", None), ("recipes", None), ("examples", None),
        ("benchmarks", (".py", ".md", ".yaml", ".j2"))]
#: measured data and run folders: what the runs wrote, not prose
SKIPPED = ("benchmarks/runs", "benchmarks/results/learning/runs")
#: the usual words of a construction log
PATTERNS = [
    r"\bissues?\s*#?\s*\d+", r"#\d{2,}\b(?!-)", r"\b(?:work|previous|last|this|earlier|next)\s+"
    r"(?:session|period)s?\b", r"\bsessions?\b", r"\byesterday\b",
    r"\blast week\b", r"\bthis morning\b", r"\bmeasured at commit\b", r"\bat commit [0-9a-f]{7}",
    r"\b(?:I|we) (?:ran|measured|tried|built|fixed|found)\b", r"\bwas not available\b",
    r"\bnot available (?:then|that day)\b", r"\b(?:filed|closed) (?:by|in)\b",
]
#: how the code changed, as a changelog tells it (specific: "before" and "now" in a timing
#: sense, "arrives before step t", "the critic as it is now", stay legitimate); a space in
#: them matches any run of white space, a line break included
CHANGE_PATTERNS = [
    r"(?-i:\bBefore,\s)", r"(?-i:\bPreviously\b)",
    r"\b(?:is|are|was|were|has|have|had)\s+now\s+[a-z]",
    r"\bnow\s+(?:shared|does|do|runs|uses|lives|holds|reads|writes|takes|gives)\b",
    r"\bused to (?:be|live)\b", r"\bno longer (?:needed|supported|used|exists?|required|applies)\b",
    r"\b(?:was|were|has been|have been|got) (?:moved|renamed|rewritten|refactored)\b",
    r"\bmoved over\b",
    r"\b(?:before|after) (?:the|this|that) (?:change|fix|refactor(?:ing)?|rewrite)\b",
    r"\bbecame the default\b",
    r"\bthe (?:old|previous) (?:code|version|fast path|implementation|behaviou?r|default)\b",
    r"\b(?:it|this|which) replaced\b", r"\b(?:reported|measured|found|shown) earlier\b",
    r"\bthe runs? before the (?:\w+ )?(?:update|change|fix|rewrite)\b",
    r"\b(?:has|have) not changed since\b", r"\bfrom an earlier (?:machine|code|version)\b",
]
CHANGE_PATTERNS = [pattern.replace(" ", r"\s+") for pattern in CHANGE_PATTERNS]
#: a commit of this repository: 7 to 40 hexadecimal digits, with at least one digit and one
#: letter (so neither "1050" nor "effaced")
COMMIT = r"(?-i:\b(?=[0-9a-f]*\d)(?=[0-9a-f]*[a-f])[0-9a-f]{7,40}\b)"
#: written by the code from the run records, which carry the commits they ran on
#: (benchmarks/learning/report.py, benchmarks/same_training.py; docs/speed.md holds the
#: speed benchmarks' results as they are): hashes allowed there
GENERATED = ("BENCHMARKS.md", "benchmarks/results/", "docs/speed.md")


def _files() -> list[Path]:
    found = []
    for name, suffixes in READ:
        path = ROOT / name
        paths = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
        for p in paths:
            relative = p.relative_to(ROOT).as_posix()
            if relative.startswith(SKIPPED) or "__pycache__" in relative:
                continue
            if suffixes is None and p.suffix in (".png", ".pt", ".pyc", ".mp4", ".csv", ".json"):
                continue
            if suffixes is not None and p.suffix not in suffixes:
                continue
            found.append(p)
    return found


def construction_words(text: str, generated: bool = False) -> list[str]:
    """The construction-log phrases in ``text``, as they appear (commit hashes too, unless
    ``text`` is ``generated`` from the run records)."""
    patterns = [*PATTERNS, *CHANGE_PATTERNS, *([] if generated else [COMMIT])]
    return [m.group(0) for pattern in patterns for m in re.finditer(pattern, text, re.I)]


def test_the_patterns_catch_a_construction_log():
    log = ("Fixed in issue 27 during the last session; measured at commit 212e5ee on the day's "
           "machine, as we measured yesterday (see #31).")
    assert len(construction_words(log)) >= 5
    assert construction_words("start_new_session=True; the session's seed; Python 3.11") == [
        "session"]  # a word of its own still counts
    assert construction_words("start_new_session=True, 2 cores, torch 2.13.0, rliable") == []


#: how the docs told of the code's changes (each must be caught)
CHANGELOG = [
    "Before, the algorithm schema lived in three places (the YAML files, a Python registry).",
    "Now dataclasses registered in Hydra's ConfigStore type every key. Before, keys were loose.",
    "keeps the transform's ring, rules and writer (`transforms/_view.py` is now shared by both)",
    "Between f41f5eb, where most of the falls suite's cells ran, and bda239f it found every leaf",
    "the package and the recipes have not changed since bda239f, nor any config",
    "the encoder learns from reconstruction alone, as ours now does.",
    "*Cells measured again*, shows both before and after the change",
    "The gap reported earlier (the authors' code at 1442 over 3 runs) was seed noise",
    "The mismatch is against a Table 1 run from an earlier machine and code version.",
    "Before `LinkEnv(collect_garbage=True)` became\n  the default, the demo gave 182.2.",
    "The env now runs the full collection, and `gc.freeze()`, at each reset.",
    "It replaced a single-seed fast path; the loop ran at 1.00x the old fast path's.",
    "The run before the\nstacked update gathered its batches straight from the storages.",
    "At 64x64 the seeds' acting is now the larger cost.",
    "the README's sections moved over unchanged, readable on GitHub",
    "The helpers were moved to `_common.py`; the queue used to live in the transform.",
]
#: the same words in a timing or a running sense (none may be caught)
NOT_A_CHANGELOG = [
    "s_n arrives before step n + d_n; the critic's optimiser step before the actor's.",
    "The actor's and the temperature's terms, on the critic as it is now (a new resampling).",
    "What the run's code is now: `git_commit`; the critics as they are now; at step 1050.",
    "the policy's action was replaced (no-op or random); previously used ticks; since then",
    "A bad value stops the run before anything is built; the old file or the new one.",
    "a later `set_seed` replaces the loaded generator; effaced; 0.0000001; 2 cores",
]


def test_the_patterns_catch_how_the_code_changed():
    for sentence in CHANGELOG:
        assert construction_words(sentence), sentence
    for sentence in NOT_A_CHANGELOG:
        assert construction_words(sentence) == [], sentence
    hashes = "git_commit: bfa0ab4926633750e87708cb791e57ce2654cb2a; f41f5eb9f5b7"
    assert construction_words(hashes) == ["bfa0ab4926633750e87708cb791e57ce2654cb2a",
                                          "f41f5eb9f5b7"]
    assert construction_words(hashes, generated=True) == []


@pytest.mark.parametrize("path", _files(), ids=lambda p: p.relative_to(ROOT).as_posix())
def test_no_construction_log_in_what_a_user_reads(path):
    relative = path.relative_to(ROOT).as_posix()
    words = construction_words(path.read_text(errors="replace"),
                               generated=relative.startswith(GENERATED))
    assert not words, f"{relative}: {words}"


def test_every_config_key_is_in_the_docs_with_what_it_holds():
    """The training page's key tables are generated from the schemas (hooks/docs_hooks.py):
    every key of every schema is a row, and every row says what the key holds."""
    import dataclasses
    import importlib.util

    from torchrl_delay.learners import LEARNERS
    from torchrl_delay.training.config import DELAY_CONFIGS, EnvConfig, TrainConfig

    spec = importlib.util.spec_from_file_location("docs_hooks", ROOT / "hooks" / "docs_hooks.py")
    hooks = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hooks)
    tables = hooks.config_tables()
    assert hooks.MARKER in (ROOT / "docs" / "training.md").read_text()
    schemas = [TrainConfig, EnvConfig, *DELAY_CONFIGS.values(),
               *(s for s in LEARNERS.values() if s.__module__.startswith("torchrl_delay."))]
    for schema in schemas:
        for field in dataclasses.fields(schema):
            rows = [r for r in hooks.schema_table(schema).splitlines()
                    if r.startswith(f"| `{field.name}` |")]
            assert len(rows) == 1, (schema.__name__, field.name)
            cells = [c.strip() for c in re.split(r"(?<!\\)\|", rows[0].strip()[1:-1])]
            assert len(cells) == 4 and cells[3], (schema.__name__, field.name, cells)
            assert rows[0] in tables

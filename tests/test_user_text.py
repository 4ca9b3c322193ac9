"""Text a user reads speaks of the library and its results, not of how it was built.

README, BENCHMARKS.md, the docs, the configs, the package, the recipes and the benchmarks'
code may name machines, versions and the authors' code's commits; they may not name issue
numbers, work sessions, days of work, commits as dates of measurements, or who did what.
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


def construction_words(text: str) -> list[str]:
    """The construction-log phrases in ``text``, as they appear."""
    return [m.group(0) for pattern in PATTERNS for m in re.finditer(pattern, text, re.I)]


def test_the_patterns_catch_a_construction_log():
    log = ("Fixed in issue 27 during the last session; measured at commit 212e5ee on the day's "
           "machine, as we measured yesterday (see #31).")
    assert len(construction_words(log)) >= 5
    assert construction_words("start_new_session=True; the session's seed; Python 3.11") == [
        "session"]  # a word of its own still counts
    assert construction_words("start_new_session=True, 2 cores, torch 2.13.0, rliable") == []


@pytest.mark.parametrize("path", _files(), ids=lambda p: p.relative_to(ROOT).as_posix())
def test_no_construction_log_in_what_a_user_reads(path):
    words = construction_words(path.read_text(errors="replace"))
    assert not words, f"{path.relative_to(ROOT)}: {words}"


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

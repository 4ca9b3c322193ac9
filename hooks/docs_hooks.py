"""MkDocs hooks: the config keys generated from the schema, and the benchmark report.

``<!-- config-keys -->`` in a page becomes one table per config schema (the train recipe's
``TrainConfig``, every registered agent's class, ``EnvConfig`` and each delay kind's
class): every key with its type, its default and its description, read from the
dataclasses themselves (their fields, their ``#:`` and trailing comments, their docstrings'
``Attributes:``), so the page cannot drift from the code. ``BENCHMARKS.md`` and the figures
and tables it links, which live beside the code, are added to the site as they are.
"""

from __future__ import annotations

import dataclasses
import inspect
import re
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
MARKER = "<!-- config-keys -->"
TIMELINE = "<!-- timeline -->"
#: files outside docs/ that the site publishes, as globs from the repository root
PUBLISHED = ("BENCHMARKS.md", "benchmarks/results/**/*.png", "benchmarks/results/*.md")


def _comments(cls: type) -> dict[str, str]:
    """Each field's ``#:`` comment lines above it and its trailing ``#`` comment."""
    found: dict[str, str] = {}
    pending: list[str] = []
    for line in inspect.getsource(cls).splitlines():
        stripped = line.strip()
        if stripped.startswith("#:"):
            pending.append(stripped[2:].strip())
            continue
        match = re.match(r"^\s{4}(\w+): [^=#]+(?:=[^#]*)?(?:#\s*(.*))?$", line)
        if match and not stripped.startswith(("def ", "return", "if ")):
            text = " ".join([*pending, match.group(2) or ""]).strip()
            if text:
                found[match.group(1)] = text
        pending = [] if not stripped.startswith("#") else pending
    return found


def _attributes(cls: type) -> dict[str, str]:
    """The ``Attributes:`` entries of the class's docstring and its bases' ("a, b: text"
    documents both)."""
    found: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        doc = inspect.getdoc(klass) if klass.__doc__ else None
        if not doc or "Attributes:" not in doc:
            continue
        section = doc.split("Attributes:", 1)[1]
        current: list[str] = []
        names: list[str] = []
        for line in [*section.splitlines(), ""]:
            entry = re.match(r"^ {4}(\w[\w, ]*): (.*)$", line)
            if entry or not line.strip() or not line.startswith("    "):
                for name in names:
                    found[name] = " ".join(current)
                names, current = [], []
                if entry:
                    names = [n.strip() for n in entry.group(1).split(",")]
                    current = [entry.group(2).strip()]
                elif line.strip() and not line.startswith(" "):
                    break
            else:
                current.append(line.strip())
    return found


def _default(field: dataclasses.Field) -> Any:
    if field.default is not dataclasses.MISSING:
        return field.default
    if field.default_factory is not dataclasses.MISSING:
        return field.default_factory()
    return None


def _cell(value: Any) -> str:
    text = str(value).replace("|", "\\|")
    return f"`{text}`" if text else ""


def schema_table(cls: type) -> str:
    """A Markdown table of ``cls``'s keys: key, type, default, what it holds."""
    from omegaconf import MISSING

    described = {**_attributes(cls), **_comments(cls)}
    rows = ["| key | type | default | what it holds |", "|---|---|---|---|"]
    for field in dataclasses.fields(cls):
        default = _default(field)
        shown = "(required)" if default == MISSING else _cell(default)
        kind = str(field.type).replace("|", "\\|")
        text = described.get(field.name, "").replace("|", "\\|")
        rows.append(f"| `{field.name}` | `{kind}` | {shown} | {text} |")
    return "\n".join(rows)


def config_tables() -> str:
    """Every schema's table, under a heading each."""
    from torchrl_delay.learners import LEARNERS
    from torchrl_delay.training.config import DELAY_CONFIGS, EnvConfig, TrainConfig

    parts = ["### The train recipe (`TrainConfig`)", "", schema_table(TrainConfig), ""]
    for name, schema in LEARNERS.items():
        if schema.__module__.startswith("torchrl_delay."):
            parts += [f"### `algo.*` with `loss: {name}` (`{schema.__name__}`)", "",
                      schema_table(schema), ""]
    parts += ["### `env.*` (`EnvConfig`)", "", schema_table(EnvConfig), ""]
    for kind, schema in DELAY_CONFIGS.items():
        parts += [f"### `delay.*` with `kind: {kind}` (`{schema.__name__}`)", "",
                  schema_table(schema), ""]
    return "\n".join(parts)


def timeline_table(steps: int = 12, low: int = 0, high: int = 3, seed: int = 0) -> str:
    """Which states arrive and which each rule uses, step by step, under one draw of
    uniform delays on {low..high}: the transforms themselves, run on an environment whose
    observation is its own generation step (``StepIndexEnv``)."""
    from torchrl.envs import TransformedEnv

    from torchrl_delay import DelayedObservation, UniformDelay
    from torchrl_delay.testing import StepIndexEnv

    used, drawn = {}, None
    for rule in ("conservative", "normal", "latest"):
        env = TransformedEnv(StepIndexEnv(), DelayedObservation(UniformDelay(low, high), rule,
                                                                info="all", seed=seed))
        rollout = env.rollout(steps)
        used[rule] = rollout["delay_used_step"].squeeze(-1).tolist()
        drawn = rollout["delay_drawn"].squeeze(-1).tolist()

    def state(n: int) -> str:
        return "–" if n < 0 else f"s_{n}"

    rows = ["| t | d_t (s_t arrives at t + d_t) | arrive at t | conservative uses | "
            "normal uses | latest uses |", "|---:|---|---|---|---|---|"]
    for t in range(steps):
        arrived = ", ".join(f"s_{n}" for n in range(t + 1) if n + drawn[n] == t) or "–"
        rows.append(f"| {t} | {drawn[t]} (at {t + drawn[t]}) | {arrived} | "
                    f"{state(used['conservative'][t])} | {state(used['normal'][t])} | "
                    f"{state(used['latest'][t])} |")
    return "\n".join(rows)


def on_page_markdown(markdown: str, page, config, files) -> str:
    if MARKER in markdown:
        markdown = markdown.replace(MARKER, config_tables())
    if TIMELINE in markdown:
        markdown = markdown.replace(TIMELINE, timeline_table())
    return markdown


def on_files(files, config):
    from mkdocs.structure.files import File

    for pattern in PUBLISHED:
        for path in sorted(ROOT.glob(pattern)):
            uri = path.relative_to(ROOT).as_posix()
            if files.get_file_from_path(uri) is None:
                files.append(File(uri, src_dir=str(ROOT), dest_dir=config["site_dir"],
                                  use_directory_urls=config["use_directory_urls"]))
    return files

"""The documentation: a short README that leads into it, a strict build, examples that run."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
#: pages for another reader than the README's (a TorchRL reviewer), led into from the docs'
#: home page instead of the README
FROM_THE_HOME_PAGE = {"docs/upstream.md"}


def _nav_pages() -> list[Path]:
    """The docs pages in the order of mkdocs.yml's nav (a reader's order)."""
    nav = yaml.safe_load((ROOT / "mkdocs.yml").read_text())["nav"]
    pages: list[str] = []

    def walk(items) -> None:
        for item in items:
            value = next(iter(item.values())) if isinstance(item, dict) else item
            if isinstance(value, list):
                walk(value)
            else:
                pages.append(value)

    walk(nav)
    return [ROOT / "docs" / page for page in pages if (ROOT / "docs" / page).exists()]


def test_the_readme_is_short_and_leads_into_the_docs():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 150
    links = re.findall(r"\]\(([^)#]+)\)", readme)
    assert any(link.startswith("docs/") for link in links)
    for link in links:
        if not link.startswith("http"):
            assert (ROOT / link).exists(), link
    pages = {p.relative_to(ROOT).as_posix() for p in _nav_pages()
             if p.parent == ROOT / "docs" and p.name != "index.md"} - FROM_THE_HOME_PAGE
    assert pages <= set(links), sorted(pages - set(links))  # the API reference: from the docs
    home = (ROOT / "docs" / "index.md").read_text()
    for page in FROM_THE_HOME_PAGE:
        assert f"]({Path(page).name})" in home, page


def test_every_docs_page_is_in_the_nav():
    in_nav = set(_nav_pages())
    for page in (ROOT / "docs").rglob("*.md"):
        assert page in in_nav, page.relative_to(ROOT)


def test_the_docs_build_in_strict_mode(tmp_path):
    """A broken link, a missing page or a reference mkdocstrings cannot resolve fails."""
    result = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-d",
                             str(tmp_path / "site")], cwd=ROOT, capture_output=True, text=True,
                            timeout=600, env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})
    assert result.returncode == 0, result.stderr[-3000:]
    training = (tmp_path / "site" / "training" / "index.html").read_text()
    assert "total_frames" in training and "belief_width" in training  # the generated keys
    assert (tmp_path / "site" / "BENCHMARKS" / "index.html").exists()
    assert (tmp_path / "site" / "reference" / "learners" / "index.html").exists()


def test_the_docs_examples_run():
    """Every Python block of the docs, page after page in the nav's order, in one namespace,
    as a reader would run them."""
    namespace: dict = {}
    ran = 0
    for page in _nav_pages():
        text = page.read_text()
        for code in [part.split("```", 1)[0] for part in text.split("```python\n")[1:]]:
            # as a reader's own file: not under this test file's __future__ imports
            exec(compile(code, str(page.relative_to(ROOT)), "exec", dont_inherit=True),
                 namespace)
            ran += 1
    assert ran >= 3
    rollout = namespace["rollout"]
    assert rollout["augmented_state"].shape == (100, 17 + 5 * 6)
    assert namespace["terms"]["loss_qvalue"].isfinite()
    live = namespace["live_rollout"]  # the live-link example: plant and proxy as processes
    assert live["augmented_state"].shape[-1] == 4 + 5
    accounts = namespace["live"].accounts()
    assert accounts["used"] > 0 and accounts["generated"] == (
        accounts["used"] + accounts["late"] + accounts["unused_at_episode_end"]
        + accounts["pending"])


def test_the_timeline_picture_is_the_transforms_own_output():
    """The timing contract's table is computed at build time: the conservative column is
    s_{t-3} from t = 3, the normal one never goes back in generation order, and each state
    a rule uses has arrived."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("docs_hooks", ROOT / "hooks" / "docs_hooks.py")
    hooks = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hooks)
    assert hooks.TIMELINE in (ROOT / "docs" / "transforms.md").read_text()
    rows = [[c.strip() for c in row.strip("|").split("|")]
            for row in hooks.timeline_table(steps=20).splitlines()[2:]]
    arrived: set[str] = set()
    last_normal = -1
    for t, (step, _, arrivals, conservative, normal, latest) in enumerate(rows):
        assert int(step) == t
        arrived |= set(arrivals.split(", ")) - {"–"}
        assert conservative == ("–" if t < 3 else f"s_{t - 3}")
        for used in (conservative, normal, latest):
            assert used == "–" or used in arrived
        if normal != "–":
            assert int(normal[2:]) >= last_normal
            last_normal = int(normal[2:])

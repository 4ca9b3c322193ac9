"""One benchmark on two versions of the library, alternated round by round in one run.

A speed claim between two versions of the code is a ratio measured side by side: machines
here differ by up to 2.5x, and one machine drifts. This runs ``benchmarks/<name>.py`` from a
git revision (checked out in a temporary worktree, its own ``torchrl_delay`` first on the
path) and from the working tree, alternately, ``--rounds`` times each, and reports per row
the median of each version's rounds and their ratio (working tree over revision: above 1 is
faster for a steps/s figure).

    python benchmarks/side_by_side.py --revision HEAD~3 transform_overhead -- --envs 1 --repeats 3

Writes ``benchmarks/results/side_by_side_<name>.json`` and ``.md``: each version's rows
(the benchmark's own JSON), their medians and ratios, the revision, and the spread.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results"


def _rows(tree: Path, name: str, args: list[str], tag: str) -> list[dict]:
    """The benchmark's rows, run from ``tree`` with that tree's package first on the path."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    script = tree / "benchmarks" / f"{name}.py"
    subprocess.run([sys.executable, str(script), *args, "--name", tag], cwd=tree, env=env,
                   check=True, stdout=subprocess.DEVNULL)
    path = tree / "benchmarks" / "results" / f"{tag}.json"
    rows = json.loads(path.read_text())
    path.unlink()
    (tree / "benchmarks" / "results" / f"{tag}.md").unlink(missing_ok=True)
    return rows if isinstance(rows, list) else rows["rows"]


def _key(row: dict) -> tuple:
    return tuple((k, v) for k, v in sorted(row.items()) if isinstance(v, int | str))


def compare(rounds: dict[str, list[list[dict]]], measure: str) -> list[dict]:
    """Per row (matched on its integer and text fields), each version's median of
    ``measure`` over its rounds, their ratio and each version's spread (min, max)."""
    table = []
    for index, row in enumerate(rounds["revision"][0]):
        values = {version: [r[index][measure] for r in runs] for version, runs in rounds.items()}
        assert all(_key(r[index]) == _key(row) for runs in rounds.values() for r in runs)
        median = {version: statistics.median(v) for version, v in values.items()}
        table.append({**dict(_key(row)), "measure": measure, **{
            f"{version}_median": round(m, 2) for version, m in median.items()},
            **{f"{version}_range": [round(min(v), 2), round(max(v), 2)]
               for version, v in values.items()},
            "ratio": round(median["working_tree"] / median["revision"], 4)})
    return table


def markdown(table: list[dict], revision: str, command: str) -> str:
    keys = [k for k in table[0] if k not in ("measure", "ratio") and not k.startswith(
        ("revision_", "working_tree_"))]
    lines = [f"Command: `{command}`; revision `{revision}` against the working tree, "
             "alternated round by round; medians over the rounds (range in brackets).", "",
             "| " + " | ".join([*keys, "measure", "revision", "working tree", "ratio"]) + " |",
             "|" + "---|" * (len(keys) + 4)]
    for row in table:
        cells = [str(row[k]) for k in keys]
        lines.append("| " + " | ".join([
            *cells, row["measure"],
            f"{row['revision_median']} [{row['revision_range'][0]}, {row['revision_range'][1]}]",
            f"{row['working_tree_median']} [{row['working_tree_range'][0]}, "
            f"{row['working_tree_range'][1]}]", f"{row['ratio']:.3f}"]) + " |")
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--revision", required=True, help="a git revision to compare against")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--measure", default="wrapped_steps_per_s",
                        help="the row field to compare")
    parser.add_argument("name", help="benchmarks/<name>.py")
    parser.add_argument("args", nargs=argparse.REMAINDER, help="-- then the benchmark's own")
    args = parser.parse_args()
    extra = args.args[1:] if args.args[:1] == ["--"] else args.args
    if not (REPO / "benchmarks" / f"{args.name}.py").is_file():
        print(f"error: name: got {args.name!r}; allowed: a script of benchmarks/",
              file=sys.stderr)
        return 2
    if args.rounds < 1:
        print(f"error: --rounds: got {args.rounds}; allowed: an integer >= 1", file=sys.stderr)
        return 2
    resolved = subprocess.run(["git", "rev-parse", "--verify", f"{args.revision}^{{commit}}"],
                              cwd=REPO, capture_output=True, text=True)
    if resolved.returncode:
        print(f"error: --revision: got {args.revision!r}; allowed: a git revision of this "
              "repository", file=sys.stderr)
        return 2
    args.revision = resolved.stdout.strip()
    with tempfile.TemporaryDirectory() as folder:
        tree = Path(folder) / "revision"
        added = subprocess.run(["git", "worktree", "add", "--detach", str(tree), args.revision],
                               cwd=REPO, capture_output=True, text=True)
        if added.returncode:
            print(f"error: --revision: {args.revision!r}: {added.stderr.strip().splitlines()[-1]}",
                  file=sys.stderr)
            return 2
        try:
            rounds: dict[str, list[list[dict]]] = {"revision": [], "working_tree": []}
            for k in range(args.rounds):
                rounds["revision"].append(_rows(tree, args.name, extra, f"_side_rev_{k}"))
                rounds["working_tree"].append(_rows(REPO, args.name, extra, f"_side_wt_{k}"))
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=REPO,
                           capture_output=True)
    table = compare(rounds, args.measure)
    command = " ".join(["python benchmarks/side_by_side.py", *sys.argv[1:]])
    record = {"benchmark": args.name, "revision": args.revision, "command": command,
              "rounds": rounds, "comparison": table}
    RESULTS.mkdir(parents=True, exist_ok=True)
    stem = RESULTS / f"side_by_side_{args.name}"
    stem.with_suffix(".json").write_text(json.dumps(record, indent=1) + "\n")
    stem.with_suffix(".md").write_text(markdown(table, args.revision, command))
    print(markdown(table, args.revision, command))
    return 0


if __name__ == "__main__":
    sys.exit(main())

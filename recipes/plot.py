"""Learning curves from run folders: `python recipes/plot.py RUNS... [--out curves.png]`.

Finds every finished run (a ``summary.json``) under the given folders, groups them by
(algorithm, environment, delay), and plots the evaluation return against environment
steps, mean ± sample std (ddof 1) over seeds, one panel per environment and delay.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np

from torchrl_delay.checks import OneLineParser, report_user_errors
from torchrl_delay.training.evaluation import read_runs


def curves(runs: list[dict]) -> dict[tuple[str, str], dict[str, tuple]]:
    """{(env, delay name): {algo: (steps, mean, std, seeds)}} over the runs' common steps."""
    grouped: dict[tuple, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    for run in runs:
        delay = run["delay"].get("name", run["delay"]["kind"])
        label = f"{run['algo']} ({run['frames']} steps)"
        grouped[(run["env"], delay)][label].append(run["evaluations"])
    out: dict = {}
    for panel, algos in grouped.items():
        out[panel] = {}
        for algo, evaluations in algos.items():
            common = sorted(set.intersection(*({e["frames"] for e in ev} for ev in evaluations)))
            if not common:
                continue
            table = np.array([[next(e["mean"] for e in ev if e["frames"] == f) for f in common]
                              for ev in evaluations])
            # the sample std (ddof 1), as BENCHMARKS.md's tables; 0 for a single seed
            std = table.std(0, ddof=1) if len(evaluations) > 1 else np.zeros(len(common))
            out[panel][algo] = (np.array(common), table.mean(0), std, len(evaluations))
    return out


#: the figure formats --out may name
FORMATS = (".png", ".pdf", ".svg")


def main(argv: list[str] | None = None) -> Path:
    parser = OneLineParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--out", type=Path, default=Path("curves.png"),
                        help="the figure: .png, .pdf or .svg")
    args = parser.parse_args(argv)
    if args.out.suffix.lower() not in FORMATS or args.out.is_dir():
        parser.error(f"--out: got {str(args.out)!r}; allowed: a file path ending in "
                     f"{', '.join(FORMATS)}")
    with report_user_errors():  # a damaged summary.json: one line naming it
        runs = read_runs(args.runs)
    if not runs:
        parser.error(f"runs: no finished run (summary.json) under {[str(r) for r in args.runs]}")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = curves(runs)
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 3.6), squeeze=False)
    for ax, ((env, delay), algos) in zip(axes[0], sorted(panels.items()), strict=True):
        for algo, (steps, mean, std, seeds) in sorted(algos.items()):
            ax.plot(steps, mean, label=f"{algo} (n={seeds})")
            ax.fill_between(steps, mean - std, mean + std, alpha=0.2)
        ax.set_title(f"{env}, delay {delay}")
        ax.set_xlabel("environment steps")
        ax.set_ylabel("evaluation return")
        ax.legend(fontsize=8)
    fig.tight_layout()
    try:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.out, dpi=120)
    except OSError as error:
        parser.error(f"--out: cannot write {args.out} ({error.strerror or error})")
    print(f"wrote {args.out} ({len(runs)} runs, {len(panels)} panels)")
    return args.out


if __name__ == "__main__":
    main()

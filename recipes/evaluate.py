"""Evaluate a trained run: `python recipes/evaluate.py RUN_DIR [--episodes N] [--video out.mp4]`.

Loads ``policy.pt`` and ``config.json`` from the run folder, rebuilds the env with the same
delay process and runs deterministic episodes. ``--video`` renders the first episode with
MuJoCo (``MUJOCO_GL=egl`` by default; use ``osmesa`` for software rendering).
"""

from __future__ import annotations

import json
import statistics
from pathlib import Path

from torchrl_delay.checks import ConfigError, OneLineParser, UserError, report_user_errors
from torchrl_delay.training.evaluation import evaluate_saved_policy


def main(argv: list[str] | None = None) -> dict:
    parser = OneLineParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--seed", type=int, default=12345)
    parser.add_argument("--video", type=Path, default=None, help="MP4 of the first episode")
    args = parser.parse_args(argv)
    if args.video is not None and args.video.suffix.lower() != ".mp4":
        parser.error(f"--video: got {str(args.video)!r}; allowed: a file path ending in .mp4")
    if not args.run_dir.is_dir():
        parser.error(f"run_dir: {args.run_dir}: no such folder")
    if not (args.run_dir / "policy.pt").exists():
        parser.error(f"run_dir: {args.run_dir} has no policy.pt (not a finished learning run)")
    with report_user_errors():  # a damaged or foreign file, an unwritable video: one line
        try:
            returns = evaluate_saved_policy(args.run_dir, args.episodes, args.seed, args.video)
        except ValueError as error:
            if isinstance(error, UserError):
                raise
            raise ConfigError(str(error)) from error
    result = {
        "run_dir": str(args.run_dir), "episodes": args.episodes, "returns": returns,
        "mean": statistics.fmean(returns), "std": statistics.pstdev(returns),
        "video": None if args.video is None else str(args.video),
    }
    print(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()

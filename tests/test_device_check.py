"""benchmarks/device_check.py: its CPU dry run writes every part, and a budget stops a part.

The check itself runs on a CUDA machine; here it runs at tiny sizes on the CPU
(``--device cpu --quick``), into a temporary folder.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import markdown
import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
import device_check  # noqa: E402

VERSIONS = ("torch", "torchrl", "tensordict", "gymnasium", "mujoco", "numpy")


def _read(out: Path) -> tuple[dict, str]:
    return (json.loads((out / "device_check.json").read_text()),
            (out / "device_check.md").read_text())


def _tables(text: str) -> int:
    return markdown.markdown(text, extensions=["tables"]).count("<table>")


def test_the_cpu_dry_run_writes_every_part_with_numbers(tmp_path):
    device_check.main(["--device", "cpu", "--quick", "--out", str(tmp_path)])
    result, text = _read(tmp_path)
    assert result["device"] == "cpu" and result["device_name"]
    assert all(result["environment"]["versions"][name] for name in VERSIONS)
    parts = result["parts"]
    assert list(parts) == list(device_check.SHARES)
    for name, part in parts.items():
        assert part["status"] == "done", (name, part)
        assert part["wall_s"] >= 0 and part["budget_s"] > 0, name
    tests = parts["tests"]
    assert tests["passed"] + tests["skipped"] == len(tests["tests"]) >= 1
    assert tests["failed"] == tests["error"] == 0
    if not torch.cuda.is_available():
        assert tests["skipped"] == len(tests["tests"])  # each needs CUDA
    for name in ("seeds", "seeds_cpu"):
        rows = parts[name]["rows"]
        assert [r["seeds"] for r in rows] == device_check.QUICK["seeds"], name
        assert all(r["steps_per_s"] > 0 and r["updates_per_s"] > 0 for r in rows), name
    assert parts["seeds_cpu"]["same_as"] == "seeds"  # the device is the CPU: measured once
    (train,) = parts["train"]["rows"]
    assert train["device"] == "cpu" and train["steps_per_s"] > 0 and train["updates_per_s"] > 0
    projected = result["projection"]
    assert [p["seeds"] for p in projected] == device_check.QUICK["seeds"]
    assert all(p["device_hours"] > 0 and p["cpu_hours"] > 0 for p in projected)
    assert result["wall_s"] >= sum(p["wall_s"] for p in parts.values())
    # the Markdown: the parts, the seeds, the projection and the train loop as tables
    assert _tables(text) == 4
    for words in ("Tests that need a device", "K seeds in one process", "Projection",
                  "The train loop", "torchrl", "mujoco"):
        assert words in text, words


def test_a_part_past_its_budget_is_cut_off_and_the_rest_still_written(tmp_path):
    device_check.main(["--device", "cpu", "--quick", "--out", str(tmp_path), "--parts",
                       "seeds", "train", "--part-budget-s", "seeds=1"])
    result, text = _read(tmp_path)
    seeds, train = result["parts"]["seeds"], result["parts"]["train"]
    assert seeds["status"] == "cut_off" and seeds["cut_off_at"] == 1 and seeds["rows"] == []
    assert seeds["wall_s"] < 30  # its worker stopped at the budget, not run to the end
    assert train["status"] == "done" and train["rows"][0]["steps_per_s"] > 0
    assert set(result["parts"]) == {"seeds", "train"}
    assert "| seeds | cut_off |" in text and "stopped at its budget before K = 1" in text
    assert _tables(text) == 4


@pytest.mark.parametrize("device", ["gpu", "cuda"])
def test_a_device_it_cannot_use_is_one_line_naming_the_argument(device, capsys):
    if device == "cuda" and torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    with pytest.raises(SystemExit) as stopped:
        device_check.main(["--device", device, "--out", "/nonexistent"])
    assert stopped.value.code == 2
    error = capsys.readouterr().err
    assert len(error.strip().splitlines()) == 1 and "--device" in error
    assert "cpu" in error and ("cuda" in error or "auto" in error)

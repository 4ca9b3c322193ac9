"""Issue 15's ablation: its suite expands to the variants it names, and its numbers."""

from __future__ import annotations

import statistics
import sys
from pathlib import Path

import pytest
from omegaconf import OmegaConf

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks" / "learning"))

import sample_efficiency as se
import sweep

from torchrl_delay.training.config import validate

CHOICES = ("init", "alpha_init", "temperature_loss", "update_order")


def test_each_variant_is_the_config_its_name_says_and_has_its_own_run_folder():
    jobs = sweep.suite_jobs("sample_efficiency")
    assert len(jobs) == 15 and len({job.run_dir for job in jobs}) == 15
    assert [job.seed for job in jobs[:12]] == [0] * 4 + [1] * 4 + [2] * 4
    assert all("variant=today" in job.name for job in jobs[12:])  # re-runs of Table 1's
    expected = {
        "today": ("default", 0.2, "log_alpha", "joint"),
        "orthogonal": ("orthogonal", 0.2, "log_alpha", "joint"),
        "temperature": ("default", 1.0, "alpha", "joint"),
        "orthogonal_temperature": ("orthogonal", 1.0, "alpha", "joint"),
        "authors": ("orthogonal", 1.0, "alpha", "sequential"),
    }
    seen = set()
    for job in jobs:
        cfg = OmegaConf.to_container(sweep._compose(job.overrides), resolve=True)
        validate(cfg)
        assert tuple(cfg[key] for key in CHOICES) == expected[cfg["variant"]]
        assert (cfg["algo"]["name"], cfg["env"]["id"], cfg["delay"]["name"]) == (
            "bpql", "HalfCheetah-v5", "constant5")
        assert cfg["total_frames"] == 60_000 and cfg["hidden"] == [256, 256]
        assert job.run_dir.parts[-5] == cfg["variant"]
        seen.add(cfg["variant"])
    assert seen == set(expected) == set(se.VARIANTS)


def _record(variant: str | None, seed: int, curve: dict[int, float], *, algo="bpql",
            delay="constant5", max_delay=5, **config) -> dict:
    evaluations = [{"frames": f, "mean": v} for f, v in sorted(curve.items())]
    return {"config": {"env": {"id": "HalfCheetah-v5"}, "algo": {"name": algo},
                       "delay": {"name": delay}, "alpha_init": 0.2, "variant": variant,
                       **config},
            "summary": {"seed": seed, "evaluations": evaluations, "max_delay": max_delay}}


def _curve(scale: float) -> dict[int, float]:
    return {f: scale * f / 1000 for f in range(5000, 100_001, 5000)}


def test_early_return_is_the_mean_at_25k_30k_35k_40k_and_refuses_a_gap():
    assert se.early_return([{"frames": f, "mean": v} for f, v in _curve(1.0).items()]) == 32.5
    with pytest.raises(ValueError, match=r"no evaluation at \[35000\]"):
        se.early_return([{"frames": f, "mean": 1.0} for f in (25_000, 30_000, 40_000)])


def test_rows_cut_table1_runs_at_60k_and_prefer_the_ablations_own_runs():
    table1 = [_record(None, s, _curve(1.0 + s), delay="uniform1-5") for s in range(3)]
    table1.append(_record(None, 0, _curve(50.0), delay="uniform1-5", init="orthogonal"))
    ablation = [_record("orthogonal", s, {f: v for f, v in _curve(2.0 * (s + 1)).items()
                                          if f <= 60_000}) for s in range(3)]
    rows = se.variant_rows(ablation, table1)
    assert [r["variant"] for r in rows] == ["today", "orthogonal"]  # VARIANTS' order
    today, orthogonal = rows
    assert today["source"] == "table1" and today["seeds"] == [0, 1, 2]
    assert today["early_by_seed"] == [32.5, 65.0, 97.5]  # the orthogonal Table 1 run is left out
    assert today["at_60k"][0] == pytest.approx(statistics.fmean([60.0, 120.0, 180.0]))
    assert today["curve"]["frames"][-1] == 60_000  # cut at 60k
    # the AUC of a line through the origin from 5k to 60k: its mean value, 32.5 * scale
    assert today["auc"][0] == pytest.approx(statistics.fmean([32.5, 65.0, 97.5]))
    assert orthogonal["early"] == pytest.approx((130.0, statistics.stdev([65.0, 130.0, 195.0])))
    own = [_record("today", 0, {f: 1.0 for f in range(5000, 60_001, 5000)})]
    assert se.variant_rows(own, table1)[0]["source"] == "ablation"


def test_verdicts_compare_each_variant_with_today_at_shared_seeds():
    table1 = [_record(None, s, _curve(1.0), delay="uniform1-5") for s in range(3)]
    ablation = [_record("authors", s, _curve(60.0)) for s in range(3)]
    lines = se.verdicts(se.variant_rows(ablation, table1))
    assert "It meets the target" in lines[0] and "all of BPQL's code's choices" in lines[0]
    assert "above them at 3 of 3 shared seeds" in lines[1]
    both = ablation + [_record("orthogonal_temperature", s, _curve(59.0)) for s in range(3)]
    order = next(line for line in se.verdicts(se.variant_rows(both, table1))
                 if "update order alone" in line)
    assert "early return +32.5" in order  # (60 - 59) x the 32.5 of a unit line
    weak = [_record("authors", s, _curve(30.0)) for s in range(2)]
    assert "Fewer than 3 seeds" in se.verdicts(se.variant_rows(weak, table1))[0]


def _finished(algo: str, delay: str, seed: int, scale: float) -> dict:
    record = _record(None, seed, _curve(scale), algo=algo, delay=delay)
    record["config"]["total_frames"] = 100_000
    record["summary"]["final_eval_return"] = record["summary"]["evaluations"][-1]["mean"]
    return record


def test_rerun_rows_set_each_new_cell_beside_the_old_one_at_the_shared_seeds():
    old = [_finished("conservative_bpql", "uniform1-5", s, 1.0) for s in range(3)]
    old += [_finished("sac", "none", s, 3.0) for s in range(3)]
    new = [_finished("conservative_bpql", "uniform1-5", s, 2.0) for s in (0, 1)]
    new.append(_finished("normal_sac", "uniform1-5", 0, 1.0))
    rows = se.rerun_rows(new, old)
    assert [r["algo"] for r in rows] == ["conservative_bpql", "normal_sac"]
    cbpql = rows[0]
    assert cbpql["new"]["seeds"] == cbpql["old"]["seeds"] == [0, 1]  # seed 2 not re-run
    assert cbpql["new"]["final"] == (200.0, 0.0) and cbpql["old"]["final"] == (100.0, 0.0)
    assert cbpql["change"]["final"] == 100.0 and cbpql["change"]["early"] == 32.5
    assert rows[1]["old"] is None  # no old normal SAC runs in this synthetic set
    lines, _ = se.rerun_section(new, old)
    assert any(line.startswith("Not re-run yet: sac (none), bpql") for line in lines)


def test_the_rerun_identity_compares_seeds_of_one_process_layout_and_names_simulated_ones():
    conservative = [_finished("conservative_bpql", "uniform1-5", s, 2.0) for s in range(3)]
    constant = [_finished("bpql", "uniform1-5", s, 2.0) for s in range(3)]
    for record in conservative + constant:
        for evaluation in record["summary"]["evaluations"]:
            evaluation["returns"] = [evaluation["mean"]]
    conservative[2]["summary"]["arrivals_simulated"] = True
    constant[1]["summary"]["evaluations"][-1]["returns"] = [0.0]  # seed 1 differs
    constant[0]["summary"]["process_seeds"] = [0, 1]  # stacked: another summation order
    assert se.rerun_identity(conservative + constant) == ([1, 2], 1, [2])
    assert se.rerun_identity(conservative) is None
    lines, rows = se.rerun_section(conservative + constant, [])
    assert rows[0]["new"]["arrivals_simulated"] == [2]
    assert "identical evaluation returns, episode for episode, in 1 of 2 shared seeds (1, 2; " \
        "conservative-BPQL simulated and checked its arrivals at 2 of them)" in "\n".join(lines)


def test_the_rerun_suite_runs_the_table1_cells_on_train_yamls_learner_defaults():
    jobs = sweep.suite_jobs("defaults_rerun")
    assert len(jobs) == 15 and [job.seed for job in jobs[:6]] == [0, 0, 1, 1, 2, 2]
    defaults = OmegaConf.to_container(sweep._compose([]), resolve=True)
    for job in jobs:
        cfg = OmegaConf.to_container(sweep._compose(job.overrides), resolve=True)
        validate(cfg)
        assert tuple(cfg[key] for key in CHOICES) == tuple(defaults[key] for key in CHOICES)
        assert cfg["total_frames"] == 100_000 and cfg["hidden"] == [256, 256]
        assert "defaults_rerun" in str(job.run_dir)
    assert {sweep._algo(job) for job in jobs[:6]} == {"conservative_bpql", "sac"}


def test_the_cpu_scale_suite_stays_on_the_learner_choices_its_runs_were_made_with():
    """Its finished runs used Table 4's choices; a job still to run must match them."""
    jobs = sweep.suite_jobs("cpu_scale")
    for job in jobs[:: max(len(jobs) // 12, 1)]:
        cfg = OmegaConf.to_container(sweep._compose(job.overrides), resolve=True)
        assert tuple(cfg[key] for key in CHOICES) == ("default", 0.2, "log_alpha", "joint")

"""The learning benchmark's machinery: sweep expansion, resumable queue, export, statistics."""

from __future__ import annotations

import json
import re
import statistics
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks" / "learning"))

import aggregate
import findings
import render
import report
import store
import sweep

from torchrl_delay.training.config import validate


def test_expansion_follows_hydra_basic_sweeper_order():
    combos = sweep.expand("bench_table1_half_cheetah")
    assert len(combos) == 3 * 4
    assert combos[0] == ["experiment=bench_table1_half_cheetah", "seed=0", "algo=conservative_bpql"]
    assert combos[1][1:] == ["seed=0", "algo=conservative_sac"]
    assert combos[-1][1:] == ["seed=2", "algo=bpql"]


def test_suite_runs_seed_by_seed_within_a_block_and_every_config_is_valid():
    jobs = sweep.suite_jobs("cpu_scale")
    assert len({job.run_dir for job in jobs}) == len(jobs)
    first_block = jobs[:12]  # Table 1 on HalfCheetah: 4 delayed agents + 2 references, 2 seeds
    assert {job.env_id for job in first_block} == {"HalfCheetah-v5"}
    assert [job.seed for job in first_block] == [0] * 6 + [1] * 6
    assert jobs[12].env_id == "InvertedPendulum-v5"
    # HalfCheetah's seed 2 comes later, in the block that names the whole experiment
    assert [job.seed for job in jobs if job.env_id == "HalfCheetah-v5"][12:18] == [2] * 6
    assert len(jobs) == 18 + 42 + 30 + 12 + 12 + 12 + 6 + 3 + 3 + 12 + 6
    for job in jobs[:: len(jobs) // 8]:
        from omegaconf import OmegaConf

        cfg = OmegaConf.to_container(sweep._compose(job.overrides), resolve=True)
        validate(cfg)
        assert cfg["hidden"] == [256, 256] and cfg["utd_ratio"] == 1  # the paper's
    by_name = {job.name: job for job in jobs}
    cbpql = by_name["experiment=bench_table1_half_cheetah seed=0 algo=conservative_bpql"]
    assert cbpql.frames == 100_000 and cbpql.run_dir.parts[-2] == "uniform1-5"


def _write_suite(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "suite.yaml"
    path.write_text(text)
    return path


def test_a_block_can_bring_part_of_a_multirun_forward_and_a_later_one_takes_the_rest(tmp_path):
    path = _write_suite(tmp_path, """
blocks:
  - [{experiment: bench_table1_inverted_pendulum, only: {delay.high: 5, seed: [1, 2]}}]
  - [bench_reference_inverted_pendulum]
  - [bench_table1_inverted_pendulum]
""")
    jobs = sweep.load_suite(path)
    assert len(jobs) == 8 + 6 + 28  # each job once, in its first block
    assert [job.seed for job in jobs[:8]] == [1] * 4 + [2] * 4  # seed by seed in a block
    assert {job.run_dir.parts[-2] for job in jobs[:8]} == {"uniform1-5"}
    assert [job.name.split()[-1] for job in jobs[:4]] == [
        "algo=conservative_bpql", "algo=conservative_sac", "algo=normal_sac", "algo=bpql"]
    assert {job.experiment for job in jobs[8:14]} == {"bench_reference_inverted_pendulum"}
    rest = jobs[14:]
    assert {job.run_dir.parts[-2] for job in rest} == {"uniform1-5", "uniform1-10", "uniform1-20"}
    assert not {job.run_dir for job in rest} & {job.run_dir for job in jobs[:8]}


@pytest.mark.parametrize("entry, message", [
    ("{experiment: bench_table1_inverted_pendulum, only: {delay.hgih: 5}}",
     "only: delay.hgih is not swept or set by bench_table1_inverted_pendulum; allowed: algo, "
     "delay.high, seed"),
    ("{experiment: bench_table1_inverted_pendulum, only: {seed: 7}}", "selects no job"),
    ("{experiment: bench_table1_inverted_pendulum, where: {seed: 1}}",
     "allowed: an experiment name, or a mapping with 'experiment'"),
])
def test_a_bad_suite_entry_is_refused_naming_it(tmp_path, entry, message):
    path = _write_suite(tmp_path, f"blocks:\n  - [{entry}]\n")
    with pytest.raises(sweep.SuiteError, match=re.escape("suite.yaml, block 0")) as error:
        sweep.load_suite(path)
    assert message in str(error.value)


def _tiny_job(tmp_path: Path, algo: str, seed: int = 0) -> sweep.Job:
    overrides = [
        "experiment=bench_reference_inverted_pendulum", f"algo={algo}", f"seed={seed}",
        "total_frames=100", "frames_per_batch=50", "init_random_frames=50", "update_after=50",
        "batch_size=16", "eval_every=100", "eval_episodes=1", "checkpoint_every=50",
        "hidden=[8]", f"runs_root={tmp_path / 'runs'}", "logger=none",
    ]
    return sweep.make_job("bench_reference_inverted_pendulum", overrides)


def test_queue_runs_exports_and_skips_finished_runs(tmp_path, capsys):
    jobs = [_tiny_job(tmp_path, "sac"), _tiny_job(tmp_path, "random")]
    results = tmp_path / "results"
    assert sweep.run(jobs, results, parallel=2, minutes=None) == 0
    records = store.load_results(results)
    assert sorted(r["config"]["algo"]["name"] for r in records) == ["random", "sac"]
    for record in records:
        assert record["summary"]["finished"] and record["config"]["git_commit"]
        assert record["config"]["seed"] == 0 and record["machine"]["torch"]
    capsys.readouterr()
    assert sweep.run(jobs, results, parallel=2, minutes=None) == 0
    assert "2 of 2 jobs done; 0 to run" in capsys.readouterr().out


def test_jobs_queued_together_start_together_and_record_who_ran_beside_them(tmp_path, capsys):
    alone, first, second = (_tiny_job(tmp_path, "random", seed) for seed in (0, 1, 2))
    first.together, second.together = (second.name,), (first.name,)
    results = tmp_path / "results"
    assert sweep.run([alone, first, second], results, parallel=2, minutes=None) == 0
    out = capsys.readouterr().out.splitlines()
    # the pair waits for a core each: nothing starts beside the lone job
    assert out[1:4] == [f"started {alone.name}", f"exported {_result(results, alone)}",
                        f"started {first.name}"]
    queue = {r["summary"]["seed"]: r["queue"] for r in store.load_results(results)}
    assert queue[0] == {"job": alone.name, "started_at_frames": 0, "beside": [],
                        "process": [alone.name]}
    assert queue[1] == {"job": first.name, "started_at_frames": 0, "beside": [second.name],
                        "process": [first.name]}
    assert queue[2] == {"job": second.name, "started_at_frames": 0, "beside": [first.name],
                        "process": [second.name]}
    # a partner with frames behind it does not hold its group back
    resumed = _tiny_job(tmp_path, "random", 3)
    resumed.run_dir.mkdir(parents=True)
    (resumed.run_dir / "progress.json").write_text(json.dumps({"frames": 50}))
    (resumed.run_dir / "checkpoint.pt").write_bytes(b"")
    fresh = _tiny_job(tmp_path, "random", 4)
    fresh.together, resumed.together = (resumed.name,), (fresh.name,)
    assert sweep._next_group([[fresh], [resumed]], results, None, 2) == [[fresh]]
    assert sweep._next_group([[fresh], [second]], results, None, 2) == [[fresh]]  # not one


def test_nothing_starts_beside_a_group_until_its_last_member_ends(tmp_path, capsys):
    short, long = _tiny_job(tmp_path, "random", 0), _tiny_job(tmp_path, "sac", 0)
    long.overrides.append("total_frames=400")  # trains 4x the steps: ends well after short
    short.together, long.together = (long.name,), (short.name,)
    after = _tiny_job(tmp_path, "random", 1)
    results = tmp_path / "results"
    assert sweep.run([short, long, after], results, parallel=2, minutes=None) == 0
    out = capsys.readouterr().out.splitlines()
    assert out.index(f"started {after.name}") > out.index(f"exported {_result(results, long)}")
    queue = {(r["config"]["algo"]["name"], r["summary"]["seed"]): r["queue"]
             for r in store.load_results(results)}
    assert queue["sac", 0]["beside"] == [short.name] and queue["random", 1]["beside"] == []


def _result(results: Path, job: sweep.Job) -> Path:
    return store.result_path(results, job.runs_root, job.run_dir)


def test_the_suite_queues_each_together_group_side_by_side(tmp_path):
    path = _write_suite(tmp_path, """
blocks:
  - [{experiment: bench_table1_inverted_pendulum, only: {delay.high: 10, seed: [1, 2]}}]
together: [[conservative_bpql, bpql]]
""")
    jobs = sweep.load_suite(path)
    assert [(job.seed, job.name.split()[-1].removeprefix("algo=")) for job in jobs] == [
        (1, "conservative_sac"), (1, "normal_sac"), (1, "conservative_bpql"), (1, "bpql"),
        (2, "conservative_sac"), (2, "normal_sac"), (2, "conservative_bpql"), (2, "bpql")]
    assert jobs[2].together == (jobs[3].name,) and jobs[3].together == (jobs[2].name,)
    assert jobs[0].together == ()
    # the real suite pairs them too
    real = {job.name: job for job in sweep.suite_jobs("cpu_scale")}
    assert real["experiment=bench_table1_inverted_pendulum delay.high=20 seed=1 "
                "algo=bpql"].together == (
        "experiment=bench_table1_inverted_pendulum delay.high=20 seed=1 algo=conservative_bpql",)


@pytest.mark.parametrize("text, message", [
    ("together: [bpql]", "together: got ['bpql']; allowed: a list of groups"),
    ("together: [[bpql]]", "each a list of two or more algo names"),
    ("pairs: [[bpql, sac]]", "unknown key pairs; allowed: blocks, together"),
])
def test_a_bad_together_entry_is_refused_naming_it(tmp_path, text, message):
    path = _write_suite(tmp_path, f"blocks:\n  - [bench_reference_inverted_pendulum]\n{text}\n")
    with pytest.raises(sweep.SuiteError, match=re.escape(message)):
        sweep.load_suite(path)


def test_a_job_that_cannot_fit_the_time_left_is_not_started(tmp_path, capsys):
    job = _tiny_job(tmp_path, "sac")
    assert sweep.run([job], tmp_path / "results", parallel=1, minutes=0.1) == 0
    assert "none fits in the time left" in capsys.readouterr().out
    assert not job.run_dir.exists()


def test_a_job_another_process_is_training_is_skipped_not_shared(tmp_path, capsys):
    from torchrl_delay.training.run_lock import hold_run_lock

    job = _tiny_job(tmp_path, "sac")
    with hold_run_lock(job.run_dir):
        assert sweep._status(job, tmp_path / "results") == "running"
        assert sweep.run([job], tmp_path / "results", parallel=1, minutes=None) == 0
    out = capsys.readouterr().out
    assert "skipped (another process is training it)" in out and "started" not in out
    assert "0 of 1 jobs done; 0 to run" in out
    assert sorted(p.name for p in job.run_dir.iterdir()) == ["run.lock"]


def test_a_resumable_job_is_estimated_by_the_frames_it_has_left(tmp_path):
    job = _tiny_job(tmp_path, "sac")
    job.frames = 30_000
    rates = {(job.env_id, "learning", 1): 100.0}
    assert sweep.estimate_s(job, rates) == pytest.approx(1.1 * 300 + 30)
    job.run_dir.mkdir(parents=True)
    (job.run_dir / "progress.json").write_text(json.dumps({"frames": 20_000}))
    assert sweep.estimate_s(job, rates) == pytest.approx(1.1 * 300 + 30)  # no checkpoint
    (job.run_dir / "checkpoint.pt").write_bytes(b"")
    assert sweep.estimate_s(job, rates) == pytest.approx(1.1 * 100 + 30)


def test_seeds_of_one_cell_run_as_one_process_each_in_its_own_run_folder(tmp_path, capsys):
    jobs = [_tiny_job(tmp_path, "sac", seed) for seed in (0, 1, 2)] + [
        _tiny_job(tmp_path, "random", 0), _tiny_job(tmp_path, "random", 1)]
    units = sweep.stack(jobs, seeds_per_process=2)
    assert [[(sweep._algo(j), j.seed) for j in unit] for unit in units] == [
        [("sac", 0), ("sac", 1)], [("sac", 2)], [("random", 0)], [("random", 1)]]
    assert sweep.stack(jobs, 1) == [[job] for job in jobs]
    command = sweep._command(units[0])
    assert command[-1] == "seeds=[0,1]" and not any(o.startswith("seed=") for o in command)
    results = tmp_path / "results"
    assert sweep.run(jobs[:3], results, parallel=1, minutes=None, seeds_per_process=2) == 0
    assert "0 of 3 jobs done; 3 to run in 2 processes" in capsys.readouterr().out
    records = {r["summary"]["seed"]: r for r in store.load_results(results)}
    assert sorted(records) == [0, 1, 2]
    for seed in (0, 1):
        assert records[seed]["summary"]["process_seeds"] == [0, 1]
        assert records[seed]["queue"]["process"] == [jobs[0].name, jobs[1].name]
        assert records[seed]["config"]["seed"] == seed
        assert (jobs[seed].run_dir / "policy.pt").exists()
    assert "process_seeds" not in records[2]["summary"]
    # a stacked process is estimated at its seeds' measured speed-up
    rates = {(jobs[0].env_id, "learning", 1): 100.0}
    speedups = tmp_path / "speedups.json"
    speedups.write_text(json.dumps({"rows": [
        {"variant": "vectorized", "threads": 1, "seeds": 2, "hidden": [8, 8],
         "vs_separate": 1.6}]}))
    assert sweep.stack_speedup(2, (8,), speedups) == 1.6
    assert sweep.stack_speedup(2, (8,), tmp_path / "none.json") == 1.0
    fresh = [_tiny_job(tmp_path / "fresh", "sac", seed) for seed in (0, 1)]
    for job in fresh:
        job.frames = 1600
    single = sweep.estimate_s(fresh[0], rates)
    stacked = sweep.unit_estimate_s(fresh, rates)
    assert single == pytest.approx(1.1 * 16 + 30)
    assert stacked == pytest.approx(1.1 * 1600 / (100 * sweep.stack_speedup(2, (8,)) / 2) + 30)


def test_result_files_are_committable_and_run_folders_are_not():
    """The aggregate is computed from committed files: a .gitignore must not swallow them."""
    import shutil
    import subprocess

    if shutil.which("git") is None or not (store.REPO / ".git").exists():
        pytest.skip("not a git checkout")
    job = sweep.suite_jobs("cpu_scale")[0]
    result = store.result_path(store.RESULTS / "cpu_scale", job.runs_root, job.run_dir)

    def ignored(path: Path) -> bool:
        command = ["git", "check-ignore", "-q", "--no-index", str(path)]
        return subprocess.run(command, cwd=store.REPO, check=False).returncode == 0

    assert not ignored(result), f"{result} is git-ignored: results would never be committed"
    assert ignored(job.run_dir / "checkpoint.pt")


def test_an_unfinished_run_is_never_exported(tmp_path):
    run_dir = tmp_path / "runs" / "sac" / "x" / "none" / "seed0"
    run_dir.mkdir(parents=True)
    (run_dir / "config.json").write_text("{}")
    (run_dir / "summary.json").write_text(json.dumps({"finished": False}))
    with pytest.raises(ValueError, match="has not finished"):
        store.export_run(run_dir, tmp_path / "out.json", "e")
    assert not (tmp_path / "out.json").exists()


def _record(algo: str, seed: int, curve: list[float], delay: str = "uniform1-5",
            env: str = "HalfCheetah-v5", frames: int = 100_000, wall: float = 100.0) -> dict:
    evaluations = [{"frames": 5000 * (i + 1), "mean": v, "returns": [v, v]}
                   for i, v in enumerate(curve)]
    return {"config": {"env": {"id": env}, "algo": {"name": algo}, "delay": {"name": delay},
                       "total_frames": frames},
            "summary": {"seed": seed, "final_eval_return": curve[-1], "evaluations": evaluations,
                        "wall_clock_s": wall, "frames": frames}}


def test_area_under_curve_is_the_trapezoid_time_average():
    evaluations = [{"frames": 0, "mean": 0.0}, {"frames": 10, "mean": 10.0},
                   {"frames": 30, "mean": 10.0}]
    assert aggregate.area_under_curve(evaluations) == pytest.approx((50 + 200) / 30)
    assert aggregate.area_under_curve([{"frames": 5, "mean": 3.0}]) == 3.0
    with pytest.raises(ValueError, match="evaluations"):
        aggregate.area_under_curve([])


SPEC = findings.report_spec("cpu_scale")
TABLES = findings.tables_of(SPEC)
R = findings.Relation


def _table(cells, table=TABLES[0]):
    return findings.table_findings(table, cells, SPEC["seeds"])


def test_the_report_reads_its_experiments_from_the_suite_file():
    assert [t.slug for t in TABLES] == ["table1_half_cheetah", "table1_inverted_pendulum_d5",
                                        "table1_inverted_pendulum_d10",
                                        "table1_inverted_pendulum_d20"]
    assert (TABLES[3].env, TABLES[3].max_delay, TABLES[3].delay) == (
        "InvertedPendulum-v5", 20, "uniform1-20")
    # every experiment a table names is one the suite runs, so no table waits on nothing
    run = {job.experiment for job in sweep.suite_jobs("cpu_scale")}
    named = {c.split("experiment=")[1].split()[0] for t in TABLES for c in t.commands}
    assert named <= run and {SPEC["fig3"]["experiment"], *SPEC["quantile"]["experiments"]} <= run


def test_the_seed_rule_is_twice_the_summed_std_and_needs_two_seeds():
    assert findings.compare((10.0, 1.0), 2, (5.0, 1.0), 2)["relation"] is R.ABOVE  # 5 > 4
    assert findings.compare((9.0, 1.0), 2, (5.0, 1.0), 2)["relation"] is R.INDISTINGUISHABLE
    assert findings.compare((0.0, 1.0), 3, (5.0, 1.0), 3) == {
        "relation": R.BELOW, "gap": -5.0, "spread": 4.0}
    assert findings.compare((10.0, 0.0), 1, (5.0, 0.0), 2)["relation"] is R.TOO_FEW_SEEDS
    assert findings.against_value((100.0, 10.0), 79.0) is R.ABOVE
    assert findings.against_value((100.0, 10.0), 81.0) is R.INDISTINGUISHABLE
    assert findings.against_value((100.0, 0.0), 50.0, seeds=1) is R.TOO_FEW_SEEDS


def test_table_rows_normalized_score_and_identity_check():
    records = [
        _record("random", 0, [-300.0], "none"), _record("random", 1, [-280.0], "none"),
        _record("sac", 0, [1000.0, 3000.0], "none"), _record("sac", 1, [1000.0, 1000.0], "none"),
        _record("conservative_bpql", 0, [100.0, 710.0], wall=101.0),
        _record("bpql", 0, [100.0, 710.0]),
        _record("conservative_bpql", 1, [5.0, 6.0]), _record("bpql", 1, [5.0, 7.0]),
    ]
    cells = aggregate.cells_of(records)
    found = _table(cells)
    rows = {row["algo"]: row for row in found["rows"]}
    # J_random = -290, J_delay-free = 2000, J = (710 + 6) / 2 = 358
    assert rows["conservative_bpql"]["normalized"] == pytest.approx((358 + 290) / 2290)
    # AUCs (time averages): random -290, delay-free (2000 + 1000) / 2, J (405 + 5.5) / 2
    assert rows["conservative_bpql"]["normalized_auc"] == pytest.approx(
        (205.25 + 290) / (1500 + 290))
    assert rows["sac"]["final"] == pytest.approx((2000.0, 2 ** 0.5 * 1000))
    assert rows["normal_sac"]["seeds"] == [] and rows["normal_sac"]["final"] is None
    identity = found["proposition_3_1"]
    assert (identity["shared"], identity["identical"], identity["simulated_seeds"]) == (2, 1, [])
    assert identity["differ"] == [{"seed": 1, "same_machine": None, "commits": None,
                                   "finals": [6.0, 7.0]}]
    assert "normal_sac" in found["missing"] and "conservative_vs_normal" not in found
    assert found["normalized"]["final"] == pytest.approx(0.283, abs=1e-3)
    assert found["normalized"]["paper"] == 0.68 and not found["normalized"]["learned_sooner"]
    wall = findings.wall_clock_findings(cells, TABLES)
    assert [p["ratio"] for p in wall["pairs"]] == [pytest.approx(1.01), 1.0]
    # the template renders what the data holds
    text = "\n".join(render.table_verdicts(TABLES[0], found, SPEC["seeds"]))
    assert "in 1 of 2 shared seeds" in text and "final 6.0 against 7.0" in text


def test_conservative_against_normal_is_judged_on_final_return_and_on_auc():
    # one conservative seed dips at its last evaluation, as InvertedPendulum's do
    records = [_record("conservative_bpql", 0, [900.0, 1000.0, 1000.0]),
               _record("conservative_bpql", 1, [900.0, 1000.0, 200.0]),
               _record("normal_sac", 0, [10.0, 20.0, 20.0]),
               _record("normal_sac", 1, [10.0, 20.0, 20.0])]
    claim = _table(aggregate.cells_of(records))["conservative_vs_normal"]
    assert claim["final"]["relation"] is R.INDISTINGUISHABLE
    assert claim["final"]["gap"] == pytest.approx(580.0)
    assert claim["final"]["spread"] == pytest.approx(2 * 565.685, abs=1e-2)
    assert claim["auc"]["relation"] is R.ABOVE
    one_seed = _table(aggregate.cells_of(records[::2]))["conservative_vs_normal"]
    assert {c["relation"] for c in one_seed.values()} == {R.TOO_FEW_SEEDS}


def test_a_table_whose_steps_mostly_fell_in_the_delay_warm_up_says_so():
    table = TABLES[3]  # InvertedPendulum-v5 at Δmax 20
    records = [_record("conservative_bpql", seed, [35.0], table.delay, table.env, 30_000)
               for seed in (0, 1)]
    for record, excluded in zip(records, (20_000, 19_000), strict=True):
        record["summary"]["frames"] = 30_000
        record["summary"]["replay"] = {"excluded": excluded}
    warmup = _table(aggregate.cells_of(records), table)["warmup"]
    assert warmup["written_fraction"] == pytest.approx(1 - 39_000 / 60_000)
    # measured on the environment itself (the committed no-op episode lengths)
    lengths = findings.noop_episode_lengths(table.env)
    assert warmup["noop_median"] == statistics.median(lengths) and len(lengths) > 1
    assert warmup["noop_within_delta"] == sum(n <= 20 for n in lengths) / len(lengths)
    for record in records:
        record["summary"]["replay"]["excluded"] = 1_000
    assert _table(aggregate.cells_of(records), table)["warmup"] is None


def test_figure_5_medians_only_pairs_that_ran_on_one_machine():
    """Sessions' machines differ in speed: a pair across boots is listed, not medianed."""
    def on(record: dict, boot: str | None) -> dict:
        return {**record, "machine": {} if boot is None else {"boot_id": boot}}

    records = [
        on(_record("conservative_bpql", 0, [1.0], wall=90.0), "a"),
        on(_record("bpql", 0, [1.0], wall=100.0), "a"),
        on(_record("conservative_bpql", 1, [1.0], wall=50.0), "b"),
        on(_record("bpql", 1, [1.0], wall=100.0), "c"),
        on(_record("conservative_bpql", 2, [1.0], wall=120.0), None),
        on(_record("bpql", 2, [1.0], wall=100.0), None),
        # a file without a boot id predates one with it: another session, another machine
        on(_record("conservative_bpql", 3, [1.0], wall=200.0), None),
        on(_record("bpql", 3, [1.0], wall=100.0), "a"),
    ]
    found = findings.wall_clock_findings(aggregate.cells_of(records), TABLES)
    assert [p["same_machine"] for p in found["pairs"]] == [True, False, None, False]
    assert {k: m["median"] for k, m in found["medians"].items()} == {
        "same_machine": pytest.approx(0.9), "not_recorded": pytest.approx(1.2)}
    assert found["other_machines"] == 2
    assert [p["together"] for p in found["pairs"]] == [None] * 4  # no queue entries

    def queued(record: dict, job: str, beside: list[str], started: int = 0) -> dict:
        return {**record, "queue": {"job": job, "beside": beside, "started_at_frames": started}}

    records[0], records[1] = queued(records[0], "c0", ["b0"]), queued(records[1], "b0", ["c0"])
    found = findings.wall_clock_findings(aggregate.cells_of(records), TABLES)
    assert found["pairs"][0]["together"] is True
    assert found["medians"]["together"]["median"] == pytest.approx(0.9)
    for changed in (queued(records[0], "c0", ["b0", "x"]), queued(records[0], "c0", ["b0"], 5)):
        found = findings.wall_clock_findings(aggregate.cells_of([changed, *records[1:]]), TABLES)
        assert found["pairs"][0]["together"] is False  # a third run beside, or resumed


def test_result_files_record_the_machine_boot(tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "config.json").write_text("{}")
    (run_dir / "summary.json").write_text(json.dumps({"finished": True}))
    record = store.export_run(run_dir, tmp_path / "out.json", "e")
    boot = Path("/proc/sys/kernel/random/boot_id")
    expected = boot.read_text().strip() if boot.exists() else None
    assert record["machine"]["boot_id"] == expected


def test_other_agents_are_read_against_the_paper_and_freeze_counts_its_frozen_steps():
    table = TABLES[1]
    assert (table.env, table.max_delay) == ("InvertedPendulum-v5", 5)

    def run(algo: str, seed: int, final: float, frozen: int = 0) -> dict:
        record = _record(algo, seed, [final], env=table.env, frames=table.frames)
        record["summary"]["frozen_steps"] = frozen
        return record

    records = [run("state_augmentation_mlp", 0, 1000.0), run("state_augmentation_mlp", 1, 990.0),
               run("delayed_sac_normal", 0, 950.0), run("delayed_sac_normal", 1, 990.0),
               run("freeze_bpql", 0, 100.0, frozen=3000), run("freeze_bpql", 1, 200.0,
                                                              frozen=6000)]
    found = _table(aggregate.cells_of(records), table)
    # the paper's delayed-SAC figure is quoted against both views
    rows = {row["algo"]: row for row in found["rows"]}
    assert rows["delayed_sac_conservative"]["paper_final"] == 964.2
    agents = found["others"]["agents"]
    assert agents["delayed_sac_normal"]["final"] == pytest.approx((970.0, 28.284), abs=1e-3)
    assert agents["delayed_sac_normal"]["against_paper"] is R.INDISTINGUISHABLE
    assert agents["delayed_sac_normal"]["quoted_as"] == "delayed_sac"
    assert agents["state_augmentation_mlp"]["against_paper"] is R.ABOVE  # the paper's 283.1
    assert agents["freeze_bpql"]["frozen_fraction"] == pytest.approx((0.1 + 0.2) / 2)
    assert found["others"]["against_conservative_bpql"] == {}  # no BPQL row yet
    records += [run("conservative_bpql", 0, 1000.0), run("conservative_bpql", 1, 1000.0)]
    against = _table(aggregate.cells_of(records), table)["others"]["against_conservative_bpql"]
    assert {a: c["relation"] for a, c in against.items()} == {
        "freeze_bpql": R.ABOVE, "delayed_sac_normal": R.INDISTINGUISHABLE,
        "state_augmentation_mlp": R.INDISTINGUISHABLE}
    assert against["state_augmentation_mlp"]["auc"][0] == pytest.approx(995.0)


def test_a_delayed_agent_whose_curve_lies_above_the_delay_free_one_is_called_out():
    records = [_record("random", 0, [0.0], "none"), _record("sac", 0, [0.0, 1000.0], "none"),
               _record("conservative_bpql", 0, [900.0, 1000.0])]
    normalized = _table(aggregate.cells_of(records))["normalized"]
    assert normalized["auc"] == pytest.approx(950 / 500) and normalized["learned_sooner"]
    assert not normalized["enough_seeds"]


FIG3 = SPEC["fig3"]


def test_figure_3_normalizes_each_agent_to_its_own_first_rate():
    records = []
    for rate, cons, normal in [(1.0, 900.0, 800.0), (5.0, 890.0, 400.0)]:
        for algo, value in (("conservative_bpql", cons), ("normal_bpql", normal)):
            records.append(_record(algo, 0, [value], f"poisson{rate}-max10",
                                   "InvertedPendulum-v5", 30_000))
    rows = findings.fig3_findings(aggregate.cells_of(records), FIG3)["rows"]
    assert rows["5.0"]["conservative_bpql"]["normalized"] == pytest.approx(890 / 900)
    assert rows["5.0"]["normal_bpql"]["normalized"] == pytest.approx(0.5)
    assert rows["3.0"]["normal_bpql"]["normalized"] is None  # not run
    assert rows["1.0"]["truncated_mean"] == pytest.approx(1.0, abs=1e-6)
    assert rows["9.0"]["truncated_mean"] < 9.0  # truncation at 10 lowers the mean


def test_the_figure_3_plot_is_drawn(tmp_path):
    records = [_record(a, 0, [900.0], "poisson1.0-max10", "InvertedPendulum-v5", 30_000)
               for a in ("conservative_bpql", "normal_bpql")]
    found = findings.fig3_findings(aggregate.cells_of(records), FIG3)
    report.plot_fig3(found, FIG3, tmp_path / "fig3.png")
    assert (tmp_path / "fig3.png").stat().st_size > 0


def _fig3_records(normal: dict[float, list[float]], conservative: float = 900.0) -> list:
    """Figure 3 records: conservative-BPQL the same at every μ, normal-BPQL's final return
    per seed at each μ as given."""
    records = []
    for rate, finals in normal.items():
        for seed, value in enumerate(finals):
            delay = f"poisson{rate}-max10"
            records += [_record("conservative_bpql", seed, [conservative], delay,
                                "InvertedPendulum-v5", 30_000),
                        _record("normal_bpql", seed, [value], delay, "InvertedPendulum-v5",
                                30_000)]
    return records


def test_figure_3_checks_conservative_runs_are_one_computation_across_rates():
    records = _fig3_records({r: [800.0, 800.0] for r in FIG3["rates"]})
    table1 = [_record("conservative_bpql", seed, [900.0], "uniform1-10", "InvertedPendulum-v5",
                      30_000) for seed in (0, 1)]
    table1[1]["summary"]["evaluations"][0]["returns"] = [900.0, 899.0]
    table1[1]["machine"], table1[1]["config"]["git_commit"] = {"boot_id": "other"}, "b" * 40
    first = next(r for r in records if r["config"]["delay"]["name"] == "poisson1.0-max10"
                 and r["summary"]["seed"] == 1
                 and r["config"]["algo"]["name"] == "conservative_bpql")
    first["machine"], first["config"]["git_commit"] = {"boot_id": "this"}, "a" * 40
    found = findings.fig3_findings(aggregate.cells_of(records + table1), FIG3)
    # 2 seeds x (4 other rates + Table 1) compared with the same seed at μ = 1
    assert found["identity"] == {"compared": 10, "differ": [
        {"seed": 1, "against": "table1", "same_machine": False,
         "commits": ["aaaaaaa", "bbbbbbb"]}]}
    assert found["conservative_span"] == 0.0
    assert found["normal_deteriorates"] is findings.Verdict.NOT_SHOWN


@pytest.mark.parametrize(("normal", "verdict"), [
    ({1.0: [800, 820], 3.0: [700, 720], 5.0: [500, 520], 7.0: [300, 320], 9.0: [100, 120]},
     findings.Verdict.HOLDS),
    ({1.0: [100, 120], 3.0: [700, 720], 5.0: [500, 520], 7.0: [300, 320], 9.0: [100, 120]},
     findings.Verdict.CONTRADICTED),
    ({1.0: [500, 520], 3.0: [700, 720], 5.0: [500, 520], 7.0: [300, 320], 9.0: [100, 120]},
     findings.Verdict.MIXED),
])
def test_figure_3_reads_the_normal_agent_against_its_own_first_rate(normal, verdict):
    found = findings.fig3_findings(aggregate.cells_of(_fig3_records(normal)), FIG3)
    assert found["normal_deteriorates"] is verdict
    # conservative-BPQL stays at 900: normal-BPQL's 110 at μ = 9 lies below it
    assert found["normal_against_conservative"]["9.0"] is R.BELOW


def test_figure_3_gives_no_verdict_on_partial_rates():
    found = findings.fig3_findings(
        aggregate.cells_of(_fig3_records({1.0: [800.0], 5.0: [700.0]})), FIG3)
    assert found["identity"] == {"compared": 1, "differ": []}
    assert not found["complete"] and "normal_deteriorates" not in found
    # every μ done, but μ = 1 has a seed more: its mean is over other seeds
    uneven = {rate: [800.0, 800.0] for rate in FIG3["rates"]}
    records = [r for r in _fig3_records(uneven) if r["summary"]["seed"] == 0
               or r["config"]["delay"]["name"] == "poisson1.0-max10"]
    found = findings.fig3_findings(aggregate.cells_of(records), FIG3)
    assert not found["complete"] and "conservative_span" not in found


QUANTILE = SPEC["quantile"]


def test_quantile_table_reports_the_fraction_of_reused_states():
    record = _record("conservative_bpql_q0.9", 0, [500.0], QUANTILE["delay"],
                     "InvertedPendulum-v5", 30_000)
    record["summary"].update(late_states=270, replay={"excluded": 3000})
    rows = findings.quantile_findings(aggregate.cells_of([record]), QUANTILE)["rows"]
    assert rows["conservative_bpql_q0.9"]["late_fraction"] == pytest.approx(270 / 27_000)
    assert rows["conservative_bpql_q0.9"]["written_fraction"] == pytest.approx(0.9)
    assert rows["conservative_bpql_q0.9"]["delta"] == 7
    assert rows["conservative_bpql"]["final"] is None


def test_quantile_verdicts_compare_each_pseudo_maximum_with_the_cap():
    def run(algo: str, seed: int, curve: list[float]) -> dict:
        record = _record(algo, seed, curve, QUANTILE["delay"], "InvertedPendulum-v5", 30_000)
        record["summary"].update(late_states=0, replay={"excluded": 0})
        return record

    records = [run("conservative_bpql", 0, [100.0]), run("conservative_bpql", 1, [110.0]),
               run("conservative_bpql_q0.9", 0, [500.0]), run("conservative_bpql_q0.9", 1,
                                                               [520.0]),
               run("conservative_bpql_q0.95", 0, [104.0]), run("conservative_bpql_q0.95", 1,
                                                               [106.0]),
               run("conservative_bpql_q0.99", 0, [5.0])]  # one seed: no verdict yet
    found = findings.quantile_findings(aggregate.cells_of(records), QUANTILE)
    assert {a: c["relation"] for a, c in found["against_cap"].items()} == {
        "conservative_bpql_q0.9": R.ABOVE, "conservative_bpql_q0.95": R.INDISTINGUISHABLE}
    assert found["against_cap"]["conservative_bpql_q0.9"]["gap"] == pytest.approx(405.0)
    assert found["rows"]["conservative_bpql_q0.95"]["delta"] == 9
    no_cap = findings.quantile_findings(aggregate.cells_of(records[2:]), QUANTILE)
    assert no_cap["against_cap"] == {}


def test_the_report_writes_its_findings_as_json_that_the_template_renders():
    found, _cells, records = report.compute("cpu_scale")
    data = json.loads(json.dumps(found))  # JSON-ready: no tuples as keys, enums as strings
    assert data["runs"] == len(records) > 0
    identity = data["tables"]["table1_half_cheetah"]["proposition_3_1"]
    assert identity["identical"] <= identity["shared"] == 3
    assert set(data["tables"]) == {t.slug for t in TABLES}
    for table in TABLES:  # every table renders from its findings
        assert render.table(table, found["tables"][table.slug], SPEC["seeds"])[0].startswith("###")


def _alive_with(text: str) -> list[str]:
    """Command lines of live processes that mention ``text``."""
    found = []
    for proc in Path("/proc").iterdir():
        try:
            cmdline = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if text in cmdline and "pytest" not in cmdline:
            found.append(cmdline)
    return found


def test_killing_the_queue_stops_its_jobs_and_a_rerun_resumes_them(tmp_path):
    import signal
    import subprocess
    import time

    job = _tiny_job(tmp_path, "sac")
    overrides = [o for o in job.overrides if not o.startswith("total_frames")]
    overrides += ["total_frames=3000", "checkpoint_every=100", "eval_every=1000"]
    results = tmp_path / "results"
    here = str(Path(sweep.__file__).parent)
    code = (
        f"import sys, pathlib; sys.path.insert(0, {here!r}); import sweep; "
        f"jobs = [sweep.make_job('bench_reference_inverted_pendulum', {overrides!r})]; "
        f"sys.exit(sweep.run(jobs, pathlib.Path({str(results)!r}), 1, None))"
    )
    queue = subprocess.Popen([sys.executable, "-c", code])
    checkpoint = job.run_dir / "checkpoint.pt"
    deadline = time.monotonic() + 120
    while not checkpoint.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert checkpoint.exists(), "the job never checkpointed"
    queue.send_signal(signal.SIGTERM)
    assert queue.wait(timeout=60) == 143
    time.sleep(1.0)
    assert not _alive_with(str(job.run_dir.parents[3])), "a job outlived its queue"
    assert not store.load_results(results) and store.finished_summary(job.run_dir) is None
    resumed_job = sweep.make_job("bench_reference_inverted_pendulum", overrides)
    assert sweep.run([resumed_job], results, parallel=1, minutes=None) == 0
    (record,) = store.load_results(results)
    assert record["summary"]["frames"] == 3000
    assert "resumed at" in (job.run_dir / "train.log").read_text()


def test_the_runs_left_are_costed_per_experiment_from_the_committed_speeds(tmp_path):
    def job(experiment: str, kind: str, frames: int, seed: int) -> sweep.Job:
        runs = tmp_path / "runs"
        return sweep.Job(experiment, [], runs / experiment / f"seed{seed}", runs, frames,
                         "InvertedPendulum-v5", kind, seed)

    learning, random = sweep.DEFAULT_RATE["learning"], sweep.DEFAULT_RATE["random"]
    jobs = [job("e1", "learning", int(learning * 3600), 0),
            job("e1", "learning", int(learning * 1800), 1),
            job("e2", "random", int(random * 3600), 0)]
    found = findings.remaining_findings(jobs, tmp_path / "no_results_yet")
    assert found["core_hours"] == pytest.approx(2.5)
    assert found["experiments"]["e1"] == {"runs": 2, "core_hours": pytest.approx(1.5)}
    assert found["runs"] == ["e1/seed0", "e1/seed1", "e2/seed0"]
    assert "| `e2` | 1 | 1.0 |" in render.remaining(found, "cpu_scale")
    assert findings.remaining_findings([], tmp_path)["core_hours"] == 0.0


def test_speeds_are_kept_per_kind_and_the_protocol_is_costed_on_the_sac_family():
    records = [_record("conservative_bpql", 0, [1.0], wall=1000.0),
               _record("bpql", 0, [1.0], wall=2000.0),
               _record("dcac", 0, [1.0], wall=4000.0)]
    records[2]["config"]["algo"]["loss"] = "dcac"
    found = findings.cost_findings(aggregate.cells_of(records))
    assert found["steps_per_s"]["learning"]["HalfCheetah-v5"]["median"] == pytest.approx(75.0)
    assert found["steps_per_s"]["dcac"]["HalfCheetah-v5"]["median"] == pytest.approx(25.0)
    assert found["protocol"]["steps_per_s"] == pytest.approx(75.0)  # not DC/AC's 25


def test_dcacs_two_targets_are_compared_where_both_ran():
    table = TABLES[1]
    records = [_record(algo, seed, [final], env=table.env, frames=table.frames)
               for algo, finals in (("dcac", (100.0, 120.0)), ("dcac_rlrd", (400.0, 420.0)))
               for seed, final in enumerate(finals)]
    found = _table(aggregate.cells_of(records), table)
    assert found["dcac_target"]["final"]["relation"] is R.BELOW
    assert found["dcac_target"]["final"]["gap"] == pytest.approx(-300.0)

# The HalfCheetah Table 1 cells and the delay-free reference on the new
# learner defaults. Conservative-BPQL and delay-free SAC first, all
# three seeds; then conservative-SAC, and BPQL at seed 2 alone (a single-seed process, so
# that it can be set bitwise beside conservative-BPQL's seed 2, which simulated its arrivals);
# then the rest. A block's seeds may share a process (--seeds-per-process).
#   python benchmarks/learning/sweep.py --suite defaults_rerun [--seeds-per-process 3]
blocks:
  - - {experiment: bench_defaults_table1_half_cheetah, only: {algo: conservative_bpql}}
    - bench_defaults_reference_half_cheetah
  - - {experiment: bench_defaults_table1_half_cheetah, only: {algo: conservative_sac}}
    - {experiment: bench_defaults_table1_half_cheetah, only: {algo: bpql, seed: 2}}
  - [bench_defaults_table1_half_cheetah]

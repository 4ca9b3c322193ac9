# Issue 15, step 4: the HalfCheetah Table 1 cells and the delay-free reference on the new
# learner defaults. Conservative-BPQL (the issue's target) and delay-free SAC first, all
# three seeds; then the other cells, seed by seed.
#   python benchmarks/learning/sweep.py --suite defaults_rerun
blocks:
  - - {experiment: bench_defaults_table1_half_cheetah, only: {algo: conservative_bpql}}
    - bench_defaults_reference_half_cheetah
  - [bench_defaults_table1_half_cheetah]

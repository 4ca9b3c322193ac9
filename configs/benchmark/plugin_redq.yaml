# An agent defined outside the library, run as one benchmark cell like ours: conservative-REDQ
# (examples/redq) beside conservative-BPQL, InvertedPendulum-v5, uniform {1..5}, 30k
# steps, 3 seeds. `config_dirs` adds the agent's config folder to Hydra's search path;
# conservative-BPQL's seeds share a process (conservative-REDQ's cannot: its loss is not the seed
# stack's).
#   python benchmarks/learning/sweep.py --suite plugin_redq
seeds_per_process: 3
config_dirs: [examples/redq/configs]
blocks:
  - - {experiment: bench_plugin_redq, only: {algo: conservative_bpql}}
    - {experiment: bench_plugin_redq, only: {algo: conservative_redq}}

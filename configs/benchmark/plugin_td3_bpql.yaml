# An agent defined outside the library, run as one benchmark cell like ours: TD3-BPQL
# (examples/td3_bpql) beside conservative-BPQL, InvertedPendulum-v5, uniform {1..5}, 30k
# steps, 3 seeds. `config_dirs` adds the agent's config folder to Hydra's search path;
# conservative-BPQL's seeds share a process (TD3-BPQL's cannot: its loss is not the seed
# stack's).
#   python benchmarks/learning/sweep.py --suite plugin_td3_bpql
seeds_per_process: 3
config_dirs: [examples/td3_bpql/configs]
blocks:
  - - {experiment: bench_plugin_td3_bpql, only: {algo: conservative_bpql}}
    - {experiment: bench_plugin_td3_bpql, only: {algo: conservative_td3_bpql}}

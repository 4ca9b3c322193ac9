# The train recipe: `python recipes/train.py [algo=...] [env=...] [delay=...] [key=value ...]`.
# Every key, its type and its default is TrainConfig in torchrl_delay/training/config.py (the
# paper's Table 4 and BPQL's code); `python recipes/train.py --cfg job` prints them composed.
# This file picks the groups: one file per algorithm, environment and delay process, each an
# instance of its schema. `experiment: quick` on the last line of the defaults list is the
# README's main job, a small run that trains on a laptop CPU in minutes; `experiment=paper`
# restores the full protocol. (It comes after _self_, so its values win over this file's.)
defaults:
  - train_schema
  - algo: conservative_bpql
  - env: inverted_pendulum
  - delay: uniform
  - _self_
  - experiment: quick
  - override hydra/job_logging: stdout

# Hydra writes nothing into a run folder: a refused or skipped run must leave the folder
# of the run it names as it was. The recipe itself writes the run's .hydra/config.yaml and
# overrides.yaml (and run_dir is where each run's files go) once the run is its own.
hydra:
  run:
    dir: .
  sweep:               # a multirun's jobs: run_dir as above, so a re-run skips finished runs
    dir: ${runs_root}
    subdir: .
  output_subdir: null
  job:
    chdir: false

# Parallel runs on one machine: `python recipes/train.py -m hydra/launcher=local seed=0,1,2`.
# Two jobs of one thread each is the best use of a 2-core machine (threads=1 in train.yaml).
defaults:
  - joblib

n_jobs: 2
backend: loky

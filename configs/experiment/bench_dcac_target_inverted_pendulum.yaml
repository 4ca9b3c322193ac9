# @package _global_
# DC/AC with the authors' code's target recursion (algo.dcac_target=rlrd) beside its paper's
# (bench_dcac_inverted_pendulum at Δmax 5): where their code and their paper disagree, both
# measured. InvertedPendulum-v5, uniform delays {1..5}, 30k steps.
#   python recipes/train.py -m experiment=bench_dcac_target_inverted_pendulum hydra/launcher=local
defaults:
  - bench_dcac_inverted_pendulum
  - _self_

algo:
  name: dcac_rlrd
  dcac_target: rlrd

hydra:
  sweeper:
    params:
      delay.high: 5
      seed: 0,1,2

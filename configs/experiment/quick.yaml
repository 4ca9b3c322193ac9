# @package _global_
# The README's main job: conservative-BPQL on InvertedPendulum-v5 under uniform delays
# {0..5} (Δmax = 5), small enough to train on 2 CPU cores in minutes. It departs from the
# paper's defaults (train.yaml, Table 4) only here: fewer steps, fewer random steps,
# smaller networks and a larger learning rate. With lr 3e-4, 64x64 networks had not
# balanced the pole after 15k steps and 128x128 ones needed 20k; with 1e-3, 64x64 ones
# did at 10k to 17.5k (seeds 0-3). 20k steps leave a margin past that; about 3 minutes
# here. `experiment=paper` undoes all of it.
total_frames: 20000
init_random_frames: 2000
update_after: 1000
hidden: [64, 64]
lr: 1.0e-3
eval_every: 2500
checkpoint_every: 2500

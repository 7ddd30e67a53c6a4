# @package _global_
# The best model this 2-core CPU trains in under an hour, data generation included:
#   python train.py experiment=cpu
# 240 everyday pile scenes (2-5 objects) x 2 noisy 640x480 views, generated into data/cache/ on the fly
# (the clear CLI's default camera; 19 min with 2 workers, labelling dominates), and 24 blobs scenes as the
# OOD test set; then 7500 steps (15-33 min with one torch thread, as busy as the other core is). Results:
# results/cpu/README.md.
# A small PointNeXt (2048 points above the table -> 256 contact candidates), Bayesian loss with the paper's
# joint mean and concentration, a concentration head that sees the mean's agreement with the prior, the
# autoregressive flow, no reconstruction head. Seed 1: of seeds 0-2 the best validation gap (0.54; 0.47,
# 0.51); the committed checkpoint (results/cpu_runs/cpu) is this run. Test error 15.9 deg (seeds 0, 2: 16.4,
# 15.8), aleatoric gap closed 0.55 (0.56, 0.54); the total uncertainty flags blobs (0.88 per scene; 0.86,
# 0.87) and EGAD meshes (0.90; 0.77, 0.81) without a stage density. results/cpu/README.md, "Stop 33".
# The stop-32 recipe (the mean by the cosine loss alone): experiment=table2 recon=false.
defaults:
  - /sim@data.generate.sim: default   # conf/sim/default.yaml, with the changes under data.generate.sim
  - override /encoder: pointnext
  - override /loss: bayes
  - override /logger: csv
  - override /scale: cpu              # conf/scale/cpu.yaml + conf/encoder_scale/<encoder>_cpu.yaml: the widths
  - _self_

recon: false
seed: 1
max_steps: 7500
pretrain_steps: 2500
run_test: true

# the paper's joint loss (mean and concentration trained together; see GraspObjective), the concentration
# capped at 100 and seeing the mean's agreement with the prior (ContactHeads.concentration_sees_prior)
loss:
  mean_loss: joint

model:
  heads:
    kappa_range: [0.01, 100.0]
    concentration_sees_prior: true

optim:
  lr: 2.0e-3
  flow_lr: 3.0e-3

data:
  data_dir: data/cache/cpu_everyday${gripper.data_suffix}
  ood_dir: data/cache/cpu_blobs${gripper.data_suffix}
  batch_size: 8
  num_workers: 0
  val_fraction: 0.05
  test_fraction: 0.05
  min_height: 0.01
  generate:
    num_scenes: 240
    ood_num_scenes: 24
    objects: everyday
    ood_objects: blobs
    seed: 0
    workers: 2
    sim:
      num_views: 2
      scene:
        min_objects: 2

trainer:
  log_every_n_steps: 50
  val_check_interval: null
  check_val_every_n_epoch: 10
  enable_progress_bar: false

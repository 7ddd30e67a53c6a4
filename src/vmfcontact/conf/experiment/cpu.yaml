# @package _global_
# The best model this 2-core CPU trains in under an hour, data generation included:
#   python train.py experiment=cpu
# 240 everyday pile scenes (2-5 objects) x 2 noisy 640x480 views, generated into data/cache/ on the fly
# (the clear CLI's default camera; 19 min with 2 workers, labelling dominates), and 24 blobs scenes as the
# OOD test set; then 7500 steps (33 min with one torch thread): 52 min here. Results: results/cpu/README.md.
# A small PointNeXt (2048 points above the table -> 256 contact candidates), Bayesian loss with the mean
# trained by the cosine loss, the autoregressive flow, no reconstruction head.
# Its flow's evidence flags no unfamiliar set (per-scene AUROC 0.41-0.51); a stage-2 density fitted afterwards,
#   python -m vmfcontact.fit_density ckpt=results/cpu_runs/cpu/checkpoints/last.ckpt steps=2000 train_files=80
# (~4-8 min), flags the EGAD meshes (0.83-0.90 per scene, two fit seeds) and not the blobs, which the likelihood
# flags (-log kappa 0.88); with the certainty budget that fit sets (quantile=0.05), the total uncertainty flags
# both (blobs 0.87 / 0.86, EGAD 0.84 / 0.85 on two sets each); results/cpu/README.md, "Stop 31".
defaults:
  - /sim@data.generate.sim: default   # conf/sim/default.yaml, with the changes under data.generate.sim
  - override /encoder: pointnext
  - override /loss: bayes
  - override /logger: csv
  - override /scale: cpu              # conf/scale/cpu.yaml + conf/encoder_scale/<encoder>_cpu.yaml: the widths
  - _self_

recon: false
max_steps: 7500
pretrain_steps: 2500
run_test: true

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

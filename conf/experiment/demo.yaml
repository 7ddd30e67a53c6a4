# @package _global_
# README's main job (make demo): a small PointNeXt + Bayesian loss + reconstruction model trained on a
# small dataset generated on the fly, evaluated on held-out and out-of-distribution scenes. CPU, minutes.
defaults:
  - override /encoder: pointnext
  - override /loss: bayes
  - override /scale: tiny

recon: true
max_steps: 1500
pretrain_steps: 500
run_test: true

model:
  heads:
    hidden_dim: 32
  folding:
    grid_size: 4
    hidden_dim: 32

flow:
  latent_dim: 8
  num_blocks: 2
  hidden_dim: 32
  n_modes: 10

optim:
  lr: 3.0e-3
  flow_lr: 3.0e-3

data:
  data_dir: data/cache/demo_everyday
  ood_dir: data/cache/demo_blobs
  num_points: 2048
  num_gt_points: 2048
  batch_size: 4
  num_workers: 0
  val_fraction: 0.2
  test_fraction: 0.2
  generate:
    num_scenes: 24
    ood_num_scenes: 6
    objects: everyday
    ood_objects: blobs
    seed: 0
    extra: ["sim.camera.width=320", "sim.camera.height=240", "sim.camera.fx=270", "sim.camera.fy=270",
            "sim.labels.pairs_per_object=8", "sim.labels.gt_points=4000", "sim.scene.max_objects=4",
            "sim.camera.renderer=tiny", "workers=2"]

trainer:
  log_every_n_steps: 10
  check_val_every_n_epoch: 10
  enable_progress_bar: false

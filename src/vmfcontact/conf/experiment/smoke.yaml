# @package _global_
defaults:
  - override /scale: tiny
# Tiny preset that finishes on a laptop CPU in about a minute: small clouds, tiny widths, few steps,
# a few scenes generated on the fly into data/cache/ when missing. Works with every encoder and loss:
#   python train.py experiment=smoke encoder=spotr loss=nll recon=true
max_steps: 30
pretrain_steps: 10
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
  n_modes: 5

data:
  data_dir: data/cache/smoke_everyday
  ood_dir: data/cache/smoke_ood
  num_points: 2048
  num_gt_points: 2048
  batch_size: 2
  num_workers: 0
  val_fraction: 0.25
  test_fraction: 0.25
  generate:
    num_scenes: 8
    ood_num_scenes: 2
    objects: everyday
    ood_objects: blobs
    seed: 0
    extra: ["sim.camera.width=320", "sim.camera.height=240", "sim.camera.fx=270", "sim.camera.fy=270",
            "sim.labels.pairs_per_object=8", "sim.labels.gt_points=4000", "sim.scene.max_objects=4"]

trainer:
  log_every_n_steps: 5
  val_check_interval: null
  check_val_every_n_epoch: 5
  enable_progress_bar: false

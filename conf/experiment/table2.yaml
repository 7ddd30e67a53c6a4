# @package _global_
# The models of the simulated Table II (benchmarks/table2.py): PointNeXt (tiny) + Bayesian loss, with and
# without reconstruction (recon=false|true), on more scenes and steps than the demo. CPU, ~10 minutes each.
defaults:
  - override /encoder: pointnext
  - override /loss: bayes
  - override /scale: tiny
  - override /logger: csv
  - override /flow: residual   # the flow the committed results/table2 models were trained with

recon: true
max_steps: 3000
pretrain_steps: 1000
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
  data_dir: data/cache/table2_everyday
  ood_dir: data/cache/table2_blobs
  num_points: 2048
  num_gt_points: 2048
  batch_size: 4
  num_workers: 0
  val_fraction: 0.1
  test_fraction: 0.1
  generate:
    num_scenes: 64
    ood_num_scenes: 6
    objects: everyday
    ood_objects: blobs
    seed: 0
    extra: ["sim.camera.width=320", "sim.camera.height=240", "sim.camera.fx=270", "sim.camera.fy=270",
            "sim.labels.pairs_per_object=8", "sim.labels.gt_points=4000", "sim.scene.max_objects=5",
            "sim.camera.renderer=tiny", "workers=2"]

trainer:
  log_every_n_steps: 20
  check_val_every_n_epoch: 20
  enable_progress_bar: false

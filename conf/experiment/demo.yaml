# @package _global_
# README's main job (make demo): a shorter cut of experiment=cpu (the same model and recipe) on fewer scenes
# and steps, then a short simulated clearing run of the model next to the scripted oracle. CPU, ~5 minutes.
defaults:
  - cpu
  - override /logger: wandb    # offline unless logged in: the dashboard of the main job
  - _self_

max_steps: 1500
pretrain_steps: 500

data:
  data_dir: data/cache/demo_everyday
  ood_dir: data/cache/demo_blobs
  val_fraction: 0.1
  test_fraction: 0.1
  generate:
    num_scenes: 48
    ood_num_scenes: 6
    extra: ["sim.scene.min_objects=2", "workers=2"]

clearing:
  rounds: 6

trainer:
  log_every_n_steps: 20

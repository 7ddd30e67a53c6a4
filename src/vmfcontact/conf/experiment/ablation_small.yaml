# @package _global_
# The 18-run grid at a scale a 2-core CPU affords (the demo's data and widths, 600 steps a run):
#   python train.py -m experiment=ablation_small hydra/launcher=joblib hydra.launcher.n_jobs=2
defaults:
  - demo
  - ablation
  - _self_

max_steps: 600
pretrain_steps: 200

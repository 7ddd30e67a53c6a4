# @package _global_
# The 18-run grid at a scale a 2-core CPU affords (the demo's data and widths, 600 steps a run):
#   python train.py -m experiment=ablation_small hydra/launcher=joblib hydra.launcher.n_jobs=2
# The recipe is experiment=cpu's (through demo): the joint mean and concentration loss where the loss has a
# concentration, kappa up to 100, a concentration head that sees the prior, seed 1.
defaults:
  - demo
  - ablation
  - _self_

max_steps: 600
pretrain_steps: 200

# @package _global_
# The 18-run grid at a scale a 2-core CPU affords (the demo's data and widths, 600 steps a run):
#   python train.py -m experiment=ablation_small hydra/launcher=joblib hydra.launcher.n_jobs=2
defaults:
  - demo
  - ablation
  - _self_

max_steps: 600
pretrain_steps: 200

# the stop-32 recipe its committed results were made with (results/ablation_small): the mean trained by
# the cosine loss alone, kappa up to 500, a concentration head blind to the prior, seed 0. experiment=cpu
# has since moved on.
seed: 0
loss:
  mean_loss: cosine

model:
  heads:
    kappa_range: [0.01, 500.0]
    concentration_sees_prior: false

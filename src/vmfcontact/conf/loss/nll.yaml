# Baseline loss: -log vMF(b | mu, kappa) (aleatoric only)
defaults:
  - base
  - _self_

baseline: nll

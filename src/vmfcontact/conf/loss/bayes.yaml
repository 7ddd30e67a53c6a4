# Baseline loss: -ELL - gamma H(posterior); trains the flow (aleatoric + epistemic)
defaults:
  - base
  - _self_

baseline: bayes

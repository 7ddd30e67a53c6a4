# Baseline loss: 1 - b.mu (deterministic)
defaults:
  - base
  - _self_

baseline: cosine

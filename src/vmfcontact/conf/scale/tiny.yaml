# @package _global_
# Tiny widths for smoke runs and tests (N ~ 2048 points, seconds a step on a CPU): the encoder's
# conf/encoder_scale/<encoder>_tiny.yaml (an encoder without one is a composition error), and here the heads,
# the flow, the FoldingNet head and the clouds.
defaults:
  - override /folding: small

model:
  heads:
    hidden_dim: 32

flow:
  latent_dim: 8
  num_blocks: 2
  hidden_dim: 32
  n_modes: 5

data:
  num_points: 2048
  num_gt_points: 2048

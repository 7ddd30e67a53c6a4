# @package _global_
# The widths of the one-hour CPU recipe (experiment=cpu and the presets built on it: demo, table2, cpu_paper,
# ablation_small): the encoder's conf/encoder_scale/<encoder>_cpu.yaml (every encoder has one, so
# encoder=pointnet2|spotr swap in at the same scale), and here the heads, the flow and the clouds.
model:
  heads:
    hidden_dim: 64

flow:
  latent_dim: 8
  num_blocks: 2
  hidden_dim: 32
  n_modes: 10

data:
  num_points: 2048
  num_gt_points: 2048

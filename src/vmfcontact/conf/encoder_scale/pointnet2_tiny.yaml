# Tiny PointNet++ for smoke runs (N ~ 2048 points): seconds per step on a CPU.
num_contacts: 256
out_dim: 24
npoints: [64, 16]
nsamples: [[8, 16, 16], [8, 16, 16], [8, 16, 16]]
width_multiplier: 0.125
attention_args: {num_layers: 1, num_heads: 2}

# Tiny PointNeXt for smoke runs (N ~ 2048 points).
num_contacts: 256
out_dim: 24
variant: s
width: 8
nsample: 16
expansion: 2
attention_args: {num_layers: 1, num_heads: 2}

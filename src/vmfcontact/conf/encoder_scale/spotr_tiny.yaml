# Tiny SPoTr for smoke runs (N ~ 2048 points).
num_contacts: 256
out_dim: 24
width: 8
blocks: [1, 1, 1, 1]
nsample: 16
num_gp: 4
expansion: 2
attention_args: {num_layers: 1, num_heads: 2}

# PointNet++ (multi-scale grouping) at the CPU recipe's scale (scale=cpu): 2048 points -> 256 contact
# candidates with 48-d features; a quarter of the paper's MLP widths, fewer centres and neighbours.
num_contacts: 256
out_dim: 48
npoints: [128, 32]
nsamples: [[16, 32, 32], [16, 32, 32], [16, 32, 32]]
width_multiplier: 0.25
attention_args: {num_layers: 1, num_heads: 4}

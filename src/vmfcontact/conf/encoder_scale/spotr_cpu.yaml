# SPoTr at the CPU recipe's scale (scale=cpu): 2048 points -> 256 contact candidates with 48-d features;
# width 16, one block a stage, 8 self-positioning points.
num_contacts: 256
out_dim: 48
width: 16
blocks: [1, 1, 1, 1]
nsample: 16
num_gp: 8
expansion: 2
attention_args: {num_layers: 1, num_heads: 4}

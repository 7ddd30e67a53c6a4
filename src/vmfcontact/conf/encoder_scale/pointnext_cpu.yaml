# PointNeXt-S at the CPU recipe's scale (scale=cpu; experiment=cpu): 2048 points -> 256 contact
# candidates with 48-d features, radius 2 cm.
num_contacts: 256
out_dim: 48
variant: s
width: 16
nsample: 16
expansion: 2
radius: 0.02
attention_args: {num_layers: 1, num_heads: 4}

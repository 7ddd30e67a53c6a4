# @package model.folding
# The FoldingNet reconstruction head at the paper's size (recon=true only): a grid folded onto the local
# surface around each contact; vmfcontact.nn.folding.FoldingHead.
_target_: vmfcontact.nn.folding.FoldingHead
in_dim: ${encoder.out_dim}
grid_size: 6           # 36 points per patch
hidden_dim: 128
radius: ${loss.patch_radius}

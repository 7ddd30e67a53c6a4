# @package model.folding
# A small FoldingNet head (scale=tiny, experiment=table2): 16 points per patch, 32 hidden units.
defaults:
  - paper
  - _self_

grid_size: 4           # 16 points per patch
hidden_dim: 32

# @package _global_
# The 18-run grid at smoke size (seconds a run): python train.py -m experiment=ablation_smoke
defaults:
  - smoke
  - ablation
  - _self_

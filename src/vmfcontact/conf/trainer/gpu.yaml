# One GPU (trainer/base.yaml has the shared settings).
defaults:
  - base
  - _self_
accelerator: gpu

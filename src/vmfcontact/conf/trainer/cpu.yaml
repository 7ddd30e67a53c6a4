# One CPU process (trainer/base.yaml has the shared settings).
defaults:
  - base
  - _self_
accelerator: cpu

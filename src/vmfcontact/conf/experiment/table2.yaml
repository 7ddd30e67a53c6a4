# @package _global_
# The models of the simulated Table II (benchmarks/table2.py): the experiment=cpu recipe (same data, model,
# labels and losses) for 2000 steps, with and without the reconstruction head (recon=false|true).
# One torch thread, the two in parallel: ~12 minutes each here.
defaults:
  - cpu
  - override /folding: small
  - _self_

max_steps: 2000
pretrain_steps: 700

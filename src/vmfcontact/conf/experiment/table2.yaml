# @package _global_
# The models of the simulated Table II (benchmarks/table2.py): the experiment=cpu recipe (same data, model,
# labels, losses and 7500 steps), without and with the reconstruction head (recon=false|true; a small
# FoldingNet). recon=false trains exactly the experiment=cpu model (the folding head is only built with
# recon=true). One torch thread: ~35 min (recon=false) and ~50 min (recon=true) here.
defaults:
  - cpu
  - override /folding: small
  - _self_

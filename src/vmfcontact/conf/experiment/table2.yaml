# @package _global_
# The models of the simulated Table II (benchmarks/table2.py): the experiment=cpu recipe (same data, model,
# labels, losses, seed and 7500 steps), without and with the reconstruction head (recon=false|true; a small
# FoldingNet). recon=false trains exactly experiment=cpu's committed model, results/cpu_runs/cpu (the folding
# head is only built with recon=true). One torch thread: ~15-35 min (recon=false) and ~20-50 min
# (recon=true) here, depending on what else runs. results/table2/README.md has the commands and the results.
defaults:
  - cpu
  - override /folding: small
  - _self_

# @package _global_
# The models of the simulated Table II (benchmarks/table2.py): the experiment=cpu recipe (same data, model,
# labels, losses and 7500 steps) as it stood at stop 32, without and with the reconstruction head
# (recon=false|true; a small FoldingNet). recon=false trains exactly that recipe's committed model,
# results/cpu_runs/cpu_stop32 (the folding head is only built with recon=true). One torch thread: ~15-35 min
# (recon=false) and ~20-50 min (recon=true) here, depending on what else runs.
defaults:
  - cpu
  - override /folding: small
  - _self_

# the stop-32 recipe its committed results were made with (results/table2): the mean trained by the cosine
# loss alone, kappa up to 500, a concentration head blind to the prior, seed 0. experiment=cpu has since
# moved on.
seed: 0
loss:
  mean_loss: cosine

model:
  heads:
    kappa_range: [0.01, 500.0]
    concentration_sees_prior: false

# @package _global_
# The experiment=cpu recipe with the paper's uncertainty configuration: the residual flow on the full
# 48-d contact features (no projection), the Bayesian loss's gradient reaching the flow and the encoder
# through the evidence (NatPN), and one loss for the likelihood's mean and concentration (mean_loss=joint).
#   python train.py experiment=cpu_paper                                  # 7500 steps (not yet run here)
#   python train.py experiment=cpu_paper max_steps=2000 pretrain_steps=700   # 29 min here, one thread, under load
# Measured at 2000 steps against the default recipe at 2000 steps (experiment=table2 recon=false), same
# data (results/cpu/README.md, "The paper's configuration"): per-scene OOD AUROC by evidence 0.92 vs 0.48
# (blobs) and 0.62 vs 0.50 (EGAD), test baseline error 20.4 vs 22.2 deg, gap closed by the aleatoric
# ranking 0.54 vs 0.40. With the old clamp at log m = 30 most test contacts reached it; evaluated without it
# (the same checkpoint) the per-scene AUROC is 0.90 (blobs) and 0.72 (EGAD), the epistemic gap 0.21 (was 0.16):
# the clamp now ends at 40 nats (the exact posterior update squares m in float32: at most ~44).
# Trained at 40 (results/cpu/README.md, "Stop 23"), three seeds: per-scene AUROC blobs 0.90 / 0.83 / 0.81,
# EGAD 0.89 / 0.71 / 0.59 (seeds 0 / 1 / 2): the separation depends on the run.
# With recon=true it is unstable: 3 of 4 runs (reconstruction weight 10 or 2500, seeds 0 and 1) diverged between
# steps 1250 and 1500, the Bayesian baseline loss first (results/cpu/README.md, "Stop 24"). Bounding the
# concentration (model.heads.kappa_range=[0.01,100.0]) kept that seed stable, but without reconstruction one
# of two seeds at 100 diverged and the other degraded ("Stop 25"). Every diverged run has 64-89% of its test
# contacts at the upper end of the log m clamp (eval.json: log_evidence_at_max), every stable run none: the
# density's KL term, sharing the flow pass with the evidence, reaches the encoder and squeezes its features.
# flow.detach_loss_input=true fits the density to detached features (a second flow pass, ~2x the step time):
# with it both of those seeds stayed stable, none at the clamp (test error 18.0 / 19.9 deg, per-scene AUROC
# blobs 0.82 / 0.85, EGAD 0.73 / 0.87). Two seeds: the shared pass stays the default until more are measured.
defaults:
  - cpu
  - override /flow: residual_truncated
  - _self_

flow:
  latent_dim: null
  num_blocks: 4
  hidden_dim: 512
  n_modes: 20
  detach_input: false
  detach_loss_input: false   # the density fit (weight 1e-4) reaches the encoder as well: see above
  loss_subset: null          # rows of the detached fit per step (null: all B x 256)
  evidence_gradient: true
  log_evidence_range: [-30.0, 40.0]

loss:
  mean_loss: joint

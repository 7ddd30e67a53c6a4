# @package _global_
# The experiment=cpu recipe with the paper's uncertainty configuration: the residual flow on the full
# 48-d contact features (no projection), the Bayesian loss's gradient reaching the flow and the encoder
# through the evidence (NatPN), and one loss for the likelihood's mean and concentration (mean_loss=joint).
#   python train.py experiment=cpu_paper                                     # 7500 steps (not yet run here)
#   python train.py experiment=cpu_paper max_steps=2000 pretrain_steps=700   # 27-60 min here, beside another run
# The density's KL term is fitted to detached features (flow.detach_loss_input; 512 random contacts a step,
# flow.loss_subset) and the concentration is bounded at 100 (model.heads.kappa_range), since stop 26
# (results/cpu/README.md, "Stop 25" and "Stop 26"). Before, one flow pass served the evidence and the KL term,
# so the KL term reached the encoder and squeezed its features: the evidence ran away to the log m clamp and
# 5 of the 7 runs of stops 24-25 diverged or degraded (64-89% of their test contacts at the clamp). With the
# detached fit, 3 of 4 runs are stable with no contact at the clamp (seeds 0, 1 with every contact; seed 0
# with 512): test error 18.0-19.9 deg, per-scene OOD AUROC by evidence blobs 0.82-0.91, EGAD 0.68-0.90 (four
# sets; the 512 run 0.89 / 0.91 / 0.90 / 0.88). Seed 1 with 512 (stop 27) degraded after step ~1550 (83% of
# the test contacts at the clamp, AUROC 0.51-0.71): the detached fit makes the runaway rarer, not impossible.
# With 512 rows a step runs ~1.5x faster than with every row, and the evidence at the matched contacts only
# (VmfContactModule.evidence_on_matched) another 2.1x.
# Stop 27: all of these runs trained the residual blocks with normflows' memory-saving estimator, which in about
# three steps of four dropped the log-det part of the evidence's gradient (nn/flow.py, _residual_layers). Fixed
# since; with that gradient in every step 3 of 3 runs ran away (results/cpu/README.md, "Stop 27").
# Stop 28: the residual blocks' log-dets enter the evidence's value but not its gradient
# (flow.evidence_log_det_gradient=false): the evidence trains the flow and the encoder through the base density at
# the flow's output, and the volume of each region is fitted by the density fit alone, over all contacts. Seed 1,
# which ran away twice without it, is stable; seed 0 ran away at step ~1300 (results/cpu/README.md, "Stop 28").
# Stop 29: why it runs away: the flow's 48-d input is rank-deficient (benchmarks/flow_input_spectrum.py), so the
# density fit has no maximum. flow.latent_noise=0.3 (noise on the normalised latent in training) held the error
# on 3 of 3 seeds but not the evidence (at the clamp on 2); 0.6 and above keep it low and uninformative.
# Stop 30: the latent is whitened (flow.normalization=whiten: identity covariance in every direction, so a collapse
# of the features cannot raise their density), with latent_noise 0.1 for the one exact null direction (the
# attention's final LayerNorm) that whitening cannot rescale. At 2000 steps seeds 0 and 1 are stable (no test
# contact at the clamp, mean test log m 10-14 nats; seed 0 ran away without it), test error 18.7-20.2 deg. At 7500
# steps seed 0 still diverged, later (step ~4750: the flow's NLL 52 -> 131 nats in 250 steps, 70% of validation
# contacts at the clamp); results/cpu/README.md, "Stop 30". Before stop 30: flow.normalization=batch
# flow.latent_noise=0.
# The paper's full gradient:
#   flow.evidence_log_det_gradient=true
# The committed runs before stop 26 (results/cpu/paper_clamp40*, "Stop 23"-"Stop 25"), but with the fixed estimator:
#   flow.detach_loss_input=false flow.loss_subset=null 'model.heads.kappa_range=[0.01,500.0]'
#   flow.evidence_log_det_gradient=true   (detach_loss_input=false needs the full gradient)
# The 7500-step preset has not been run here: experiment=cpu (the autoregressive flow on detached features)
# stays the default recipe until it is.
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
  detach_loss_input: true    # the density fit (weight 1e-4) does not reach the encoder: see above
  loss_subset: 512           # rows of that fit per step, of the batch's 8 x 256 (null: all)
  evidence_gradient: true
  evidence_log_det_gradient: false   # the residual log-dets in the evidence's value only: see above
  log_evidence_range: [-30.0, 40.0]
  normalization: whiten      # see "Stop 30" above
  latent_noise: 0.1

model:
  heads:
    kappa_range: [0.01, 100.0]

loss:
  mean_loss: joint

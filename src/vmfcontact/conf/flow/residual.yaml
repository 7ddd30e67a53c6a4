# normflows residual flow on a trainable 20-component GMM base, over a NatPN-style projected latent.
# Eval-mode log-det: exact (latent_dim VJPs + slogdet; deterministic). Training: normflows' unbiased estimator.
_target_: vmfcontact.nn.flow.DensityFlow
family: residual           # residual | coupling | autoregressive | radial (one option file each)
estimator: exact           # exact | truncated (see residual_truncated.yaml)
in_dim: ${encoder.out_dim}
latent_dim: 16             # null: the flow models the full features (paper; use estimator=truncated there)
num_blocks: 4
hidden_dim: 64
n_modes: 20
lipschitz_const: 0.97
eval_terms: 4              # used by estimator=truncated only
eval_probes: 1
probe_seed: 0
budget: normal             # log N_H: constant | half_dim | dim | normal | centered
target_log_evidence: 3.0     # budget=centered: log m of a typical training contact
log_evidence_range: [-30.0, 30.0]
detach_input: true         # the flow models the features; it does not reshape the encoder
latent_noise: 0.0          # std of the noise on the normalised latent in training (0: none; see nn/flow.py)
normalization: batch       # batch (per-coordinate batch norm) | whiten (identity covariance; see nn/flow.py)
evidence_gradient: false   # true: the Bayesian loss also trains the flow (NatPN); see nn/flow.py
input_gradient_scale: 1.0   # with detach_input=false: the factor on the gradient the flow sends the encoder
evidence_log_det_gradient: true   # false: the residual log-dets enter the evidence, not its gradient

# The paper's setting: a normflows residual flow on the full contact features (no projection), 4 blocks of
# LipschitzMLP [C, 512, 512, C], 20-GMM base. Training: normflows' unbiased estimator. Eval: a deterministic
# truncated log-det series, sum_{k<=eval_terms} (-1)^(k+1) tr(J^k) / k, traces from eval_probes fixed
# Rademacher probes (seeded; null: exact traces). Cost per block: 1 forward + eval_terms * eval_probes VJPs.
_target_: vmfcontact.nn.flow.DensityFlow
family: residual
estimator: truncated
in_dim: ${encoder.out_dim}
latent_dim: null
num_blocks: 4
hidden_dim: 512
n_modes: 20
lipschitz_const: 0.97
eval_terms: 4
eval_probes: 1
probe_seed: 0
budget: normal
target_log_evidence: 3.0     # budget=centered: log m of a typical training contact
log_evidence_range: [-30.0, 30.0]
detach_input: true
latent_noise: 0.0          # std of the noise on the normalised latent in training (0: none; see nn/flow.py)
normalization: batch       # batch (per-coordinate batch norm) | whiten (identity covariance; see nn/flow.py)
evidence_gradient: false
input_gradient_scale: 1.0   # with detach_input=false: the factor on the gradient the flow sends the encoder
evidence_log_det_gradient: true   # false: the residual log-dets enter the evidence, not its gradient

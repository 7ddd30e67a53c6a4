# Masked autoregressive flow (normflows MaskedAffineAutoregressive, MAF; one MADE pass per layer in the density
# direction, halves swapped between layers) on the projected latent, trainable GMM base. Exact log-det.
_target_: vmfcontact.nn.flow.DensityFlow
family: autoregressive
in_dim: ${encoder.out_dim}
latent_dim: 16
num_blocks: 4              # MAF layers
hidden_dim: 64             # MADE width
n_modes: 20
budget: normal
target_log_evidence: 3.0     # budget=centered: log m of a typical training contact
log_evidence_range: [-30.0, 30.0]
detach_input: true
latent_noise: 0.0          # std of the noise on the normalised latent in training (0: none; see nn/flow.py)
normalization: batch       # batch (per-coordinate batch norm) | whiten (identity covariance; see nn/flow.py)
evidence_gradient: false

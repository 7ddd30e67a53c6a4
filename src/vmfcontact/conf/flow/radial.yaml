# Radial flows (normflows Radial) on the projected latent, trainable GMM base: no neural network, exact log-det.
_target_: vmfcontact.nn.flow.DensityFlow
family: radial
in_dim: ${encoder.out_dim}
latent_dim: 16
num_blocks: 8              # radial layers
hidden_dim: 0              # unused (radial layers have no network); kept so experiment presets can set it
n_modes: 20
budget: normal
target_log_evidence: 3.0     # budget=centered: log m of a typical training contact
log_evidence_range: [-30.0, 30.0]
detach_input: true
latent_noise: 0.0          # std of the noise on the normalised latent in training (0: none; see nn/flow.py)
normalization: batch       # batch (per-coordinate batch norm) | whiten (identity covariance; see nn/flow.py)
evidence_gradient: false

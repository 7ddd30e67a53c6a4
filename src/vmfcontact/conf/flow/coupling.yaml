# RealNVP affine coupling layers (normflows MaskedAffineFlow, alternating masks, tanh-bounded log-scales) on the
# projected latent, trainable GMM base. Exact closed-form log-det, the same in training and eval.
_target_: vmfcontact.nn.flow.DensityFlow
family: coupling
in_dim: ${encoder.out_dim}
latent_dim: 16
num_blocks: 4              # coupling layers
hidden_dim: 64             # width of each layer's scale and shift MLPs
n_modes: 20
budget: normal
target_log_evidence: 3.0     # budget=centered: log m of a typical training contact
log_evidence_range: [-30.0, 30.0]
detach_input: true
latent_noise: 0.0          # std of the noise on the normalised latent in training (0: none; see nn/flow.py)
normalization: batch       # batch (per-coordinate batch norm) | whiten (identity covariance; see nn/flow.py)
evidence_gradient: false

# normflows residual flow on a trainable 20-component GMM base, over a NatPN-style projected latent.
_target_: vmfcontact.nn.flow.DensityFlow
in_dim: ${encoder.out_dim}
latent_dim: 16             # null: the flow models the full features (paper; slow in eval mode)
num_blocks: 4
hidden_dim: 64
n_modes: 20
lipschitz_const: 0.97
budget: normal             # log N_H: constant | half_dim | dim | normal
log_evidence_range: [-30.0, 30.0]
detach_input: true         # the flow models the features; it does not reshape the encoder
evidence_gradient: false   # true: the Bayesian loss also trains the flow (NatPN); see nn/flow.py

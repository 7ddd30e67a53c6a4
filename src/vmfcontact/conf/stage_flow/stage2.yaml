# @package model.stage_flow
# Evidence from the encoder's third stage as well (loss=bayes only): a masked autoregressive flow on that
# stage's features at each contact (input detached), mapped onto the flow's log m by running statistics; a
# contact is as familiar as the less familiar of the two (vmfcontact.nn.stage_density.StageDensity).
_target_: vmfcontact.nn.stage_density.StageDensity
stage: 2                   # EncoderOutput.levels index: 0 = the contact level; its channels come from the encoder
in_dim: null
latent_dim: 16
num_blocks: 4
hidden_dim: 64
n_modes: 20
family: autoregressive
normalization: batch       # batch | whiten (python -m vmfcontact.fit_density fits one post hoc, whitened by default)
latent_noise: 0.0
combine: min               # min (the less familiar layer) | mean (of the two z-scores)
evidence_offset: 0.0       # nats on log m in eval mode (fit_density sets it: the certainty budget)

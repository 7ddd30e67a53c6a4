# PointNeXt (S or B) with InvResMLP blocks, set abstraction + feature propagation (radii in metres).
# The first stage samples num_contacts points (the contact candidates); later stages use `strides`.
# Build alone: hydra.utils.instantiate(OmegaConf.load("conf/encoder/pointnext.yaml"))
_target_: vmfcontact.nn.encoders.PointNeXtEncoder
_convert_: all
num_contacts: 2000   # N'
out_dim: 240         # C
variant: b           # b: width 32, blocks [2, 3, 2, 2]; s: width 32, blocks [1, 1, 1, 1], residual 2-layer SA
width: null          # null: the variant's
blocks: null         # null: the variant's (the set abstraction counts as one block per stage)
strides: [4, 4, 4]   # after the contact level: 2000 -> 500 -> 125 -> 31
radius: 0.04         # first set abstraction; x radius_scaling per step
radius_scaling: 2.0
nsample: 32
expansion: 4
sa_layers: null
sa_use_res: null
decoder_layers: 2
attention: true
attention_args:
  num_layers: 2
  num_heads: 8
  ffn_ratio: 2.0
  dropout: 0.0
  min_wavelength: 0.01
  max_wavelength: 2.0

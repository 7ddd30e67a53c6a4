# SPoTr: self-positioning point attention + local point attention (radii in metres).
# Follows the vMF-Contact authors' SPoTr settings (first stage 20000 -> 2000, then strides 4, 2, 2) except
# nsample (authors: 128; 32 here for CPU memory -- set nsample=128 to match).
# Build alone: hydra.utils.instantiate(OmegaConf.load("conf/encoder/spotr.yaml"))
_target_: vmfcontact.nn.encoders.SPoTrEncoder
_convert_: all
num_contacts: 2000   # N'
out_dim: 240         # C
width: 64
blocks: [4, 4, 4, 4]
strides: [4, 2, 2]
radius: 0.1
radius_scaling: 2.0
nsample: 32
num_gp: 16           # self-positioning points
gamma: 16.0          # spatial kernel exp(-gamma d^2)
tau: 1.0             # attention temperature (the authors' config says 0.5, their code uses 1)
expansion: 4
decoder_layers: 2
attention: true
attention_args:
  num_layers: 2
  num_heads: 8
  ffn_ratio: 2.0
  dropout: 0.0
  min_wavelength: 0.01
  max_wavelength: 2.0

# PointNet++ with multi-scale grouping, as Contact-GraspNet configures it (radii in metres).
# Level 1 has num_contacts FPS centres (the contact candidates; Contact-GraspNet: 2048, paper: 2000).
# Build alone: hydra.utils.instantiate(OmegaConf.load("conf/encoder/pointnet2.yaml"))
_target_: vmfcontact.nn.encoders.PointNet2Encoder
_convert_: all
num_contacts: 2000   # N'
out_dim: 240         # C
npoints: [512, 128]  # centres of levels 2 and 3
radii:
  - [0.02, 0.04, 0.08]
  - [0.04, 0.08, 0.16]
  - [0.08, 0.16, 0.32]
nsamples:
  - [32, 64, 128]
  - [64, 64, 128]
  - [64, 64, 128]
mlps:
  - [[32, 32, 64], [64, 64, 128], [64, 96, 128]]
  - [[64, 64, 128], [128, 128, 256], [128, 128, 256]]
  - [[64, 64, 128], [128, 128, 256], [128, 128, 256]]
global_mlp: [256, 512, 1024]
fp_mlps: [[256, 256], [256, 128], [128, 128, 128]]  # coarse -> fine
width_multiplier: 1.0   # scales every MLP width (tests: 0.125)
attention: true         # geometric self-attention (3-D RoPE + cross-attention to level 3)
attention_args:
  num_layers: 2
  num_heads: 8          # head size out_dim / num_heads must be a multiple of 6
  ffn_ratio: 2.0
  dropout: 0.0
  min_wavelength: 0.01  # metres
  max_wavelength: 2.0

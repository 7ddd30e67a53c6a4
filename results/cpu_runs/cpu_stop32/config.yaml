encoder:
  _target_: vmfcontact.nn.encoders.PointNeXtEncoder
  _convert_: all
  num_contacts: 256
  out_dim: 48
  variant: s
  width: 16
  blocks: null
  strides:
  - 4
  - 4
  - 4
  radius: 0.02
  radius_scaling: 2.0
  nsample: 16
  expansion: 2
  sa_layers: null
  sa_use_res: null
  decoder_layers: 2
  attention: true
  attention_args:
    num_layers: 1
    num_heads: 4
    ffn_ratio: 2.0
    dropout: 0.0
    min_wavelength: 0.01
    max_wavelength: 2.0
loss:
  _target_: vmfcontact.objective.GraspObjective
  weights:
    width: 10.0
    score: 0.1
    baseline: 0.1
    approach: 0.1
    flow: 0.0001
    reconstruction: 10.0
  entropy_weight: 1.0e-06
  match_radius: 0.01
  match_max_angle_deg: null
  score_radius: 0.005
  patch_radius: 0.02
  patch_points: 32
  pretrain_steps: ${pretrain_steps}
  mean_loss: cosine
  baseline: bayes
flow:
  _target_: vmfcontact.nn.flow.DensityFlow
  family: autoregressive
  in_dim: ${encoder.out_dim}
  latent_dim: 8
  num_blocks: 2
  hidden_dim: 32
  n_modes: 10
  budget: normal
  log_evidence_range:
  - -30.0
  - 30.0
  detach_input: true
  evidence_gradient: false
data:
  _target_: vmfcontact.data.datamodule.SceneDataModule
  data_dir: data/cache/cpu_everyday
  ood_dir: data/cache/cpu_blobs
  num_points: 2048
  num_gt_points: 2048
  batch_size: 8
  val_fraction: 0.05
  test_fraction: 0.05
  num_workers: 0
  rotate: true
  jitter: 0.001
  split_seed: 0
  min_height: 0.01
  generate:
    num_scenes: 240
    ood_num_scenes: 24
    objects: everyday
    ood_objects: blobs
    seed: 0
    extra:
    - sim.num_views=2
    - sim.scene.min_objects=2
    - workers=2
logger:
  _target_: lightning.pytorch.loggers.CSVLogger
  save_dir: ${hydra:runtime.output_dir}
  name: csv
trainer:
  _target_: lightning.Trainer
  accelerator: cpu
  devices: 1
  max_steps: ${max_steps}
  gradient_clip_val: 1.0
  log_every_n_steps: 50
  val_check_interval: null
  check_val_every_n_epoch: 10
  inference_mode: false
  enable_progress_bar: false
  default_root_dir: ${hydra:runtime.output_dir}
recon: false
seed: 0
max_steps: 7500
pretrain_steps: 2500
ckpt_path: null
run_test: true
clearing:
  rounds: 0
  objects: everyday
  scene: pile
  seed: 1000
model:
  heads:
    _target_: vmfcontact.nn.heads.ContactHeads
    in_dim: ${encoder.out_dim}
    hidden_dim: 64
    num_bins: 19
    max_width: 0.08
    kappa_range:
    - 0.01
    - 500.0
    max_offset: 0.0
  folding:
    _target_: vmfcontact.nn.folding.FoldingHead
    in_dim: ${encoder.out_dim}
    grid_size: 6
    hidden_dim: 128
    radius: ${loss.patch_radius}
  prior_concentration: 1.0
  exact_posterior: true
optim:
  lr: 0.002
  flow_lr: 0.003
  weight_decay: 0.0
  scheduler: cosine
  lipschitz_iterations: 5

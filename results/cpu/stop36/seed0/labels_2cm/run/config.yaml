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
  mean_loss: joint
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
  target_log_evidence: 3.0
  log_evidence_range:
  - -30.0
  - 30.0
  detach_input: true
  latent_noise: 0.0
  normalization: batch
  evidence_gradient: false
data:
  _target_: vmfcontact.data.datamodule.SceneDataModule
  data_dir: data/cache/cpu_everyday${gripper.data_suffix}
  ood_dir: data/cache/cpu_blobs${gripper.data_suffix}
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
    sim:
      num_views: 2
      max_points: 20000
      keep_background: true
      normal_knn: 30
      depth_correction: true
      scene:
        layout: pile
        min_objects: 2
        max_objects: 5
        workspace: 0.3
        bin_size: 0.15
        remove_bin: true
        time_step: 0.004166666666666667
        max_settle_steps: 1200
        rest_linear: 0.005
        rest_angular: 0.05
        sample_with_replacement: false
      camera:
        width: 640
        height: 480
        fx: 540.0
        fy: 540.0
        cx: null
        cy: null
        near: 0.1
        far: 2.0
        radius_min: 0.48
        radius_max: 0.72
        polar_min: 0.0
        polar_max: 0.7853981633974483
        target:
        - 0.15
        - 0.15
        - 0.0
        renderer: auto
        noise: dex
      labels:
        pairs_per_object: 32
        candidates_per_object: 256
        num_approaches: 12
        max_tilt: 0.19634954084936207
        friction_angle: 0.39269908169872414
        min_width: 0.002
        max_width: null
        pregrasp_clearance: 0.02
        collision_margin: 0.004
        approach_clearance: 0.05
        gt_points: 20000
    num_scenes: 240
    ood_num_scenes: 24
    objects: everyday
    ood_objects: blobs
    seed: 0
    workers: 2
  sample_seed: ${seed}
  on_bad_file: raise
  cache_scenes: false
  gripper: ${gripper}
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
  precision: 32-true
  log_every_n_steps: 50
  val_check_interval: null
  check_val_every_n_epoch: 10
  inference_mode: false
  enable_progress_bar: false
  default_root_dir: ${hydra:runtime.output_dir}
gripper:
  _target_: vmfcontact.gripper.Gripper
  name: franka
  depth: 0.1034
  max_width: 0.08
  finger_joint_z: 0.0584
  finger_thickness: 0.0265
  finger_half_width: 0.0105
  finger_z:
  - 0.0585
  - 0.1123
  palm_half_x: 0.104
  palm_half_y: 0.0317
  palm_z:
  - -0.026
  - 0.066
  palm_mesh: franka_panda/meshes/collision/hand.obj
  finger_mesh: franka_panda/meshes/collision/finger.obj
  finger_force: 40.0
  finger_speed: 0.1
  palm_mass: 0.81
  finger_mass: 0.1
  friction: 1.0
  data_suffix: ''
model:
  folding:
    _target_: vmfcontact.nn.folding.FoldingHead
    in_dim: ${encoder.out_dim}
    grid_size: 6
    hidden_dim: 128
    radius: ${loss.patch_radius}
  heads:
    _target_: vmfcontact.nn.heads.ContactHeads
    in_dim: ${encoder.out_dim}
    hidden_dim: 64
    num_bins: 19
    max_width: ${gripper.max_width}
    kappa_range:
    - 0.01
    - 100.0
    max_offset: 0.0
    concentration_sees_prior: true
  prior_concentration: 1.0
  exact_posterior: true
recon: false
seed: 0
max_steps: 7500
pretrain_steps: 2500
ckpt_path: null
checkpoint_every: 500
run_test: true
clearing:
  rounds: 0
  objects: everyday
  layout: pile
  seed: 1000
optim:
  lr: 0.002
  flow_lr: 0.003
  weight_decay: 0.0
  scheduler: cosine
  lipschitz_iterations: 5

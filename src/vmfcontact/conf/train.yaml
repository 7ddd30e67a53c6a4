# python train.py encoder=pointnext loss=bayes recon=true      (every key below is an override)
# Groups mirror the code: conf/<group>/<option>.yaml instantiates with _target_.
defaults:
  - encoder: pointnext     # pointnet2 | pointnext | spotr
  - loss: bayes            # cosine | nll | bayes
  - flow: autoregressive   # the density flow (loss=bayes only): autoregressive | coupling | radial | residual | residual_truncated
  - data: scenes
  - logger: wandb          # wandb (offline unless logged in) | csv | none
  - trainer: cpu           # cpu | gpu | ddp
  - gripper: franka        # franka | robotiq_2f85: conf/gripper/<name>.yaml (labels, width range, poses, clearing)
  - folding: paper         # paper | small: the reconstruction head (recon=true only), at model.folding
  - stage_flow: null       # null | stage2: evidence from an encoder stage too (loss=bayes only), at model.stage_flow
  - _self_
  - scale: paper           # paper | tiny: conf/scale/<scale>.yaml (heads, flow, folding, data) on top of the above
  - encoder_scale@encoder: ${encoder}_${scale}   # and conf/encoder_scale/<encoder>_<scale>.yaml (required)
  - experiment: null       # e.g. experiment=smoke

recon: false               # FoldingNet reconstruction head (a plain boolean: recon=true, recon=false,true)
seed: 0
max_steps: 20000
pretrain_steps: 4000       # encoder + heads only; then flow and reconstruction join (paper)
ckpt_path: null            # resume: "last" (this run directory's last.ckpt; warns and starts at 0 when absent) or a path
checkpoint_every: 500      # steps between checkpoints (last.ckpt, written atomically); capped at max_steps
run_test: true             # after training: vmfcontact.evaluate on the test and OOD sets -> eval.json, metrics.json
clearing:                  # after training: a short simulated clearing run, model next to the oracle (rounds: 0 = off)
  rounds: 0
  objects: everyday
  layout: pile
  seed: 1000

model:
  heads:
    _target_: vmfcontact.nn.heads.ContactHeads
    in_dim: ${encoder.out_dim}
    hidden_dim: 128
    num_bins: 19           # approach bins over 0-180 degrees
    max_width: ${gripper.max_width}  # m: the gripper's opening
    kappa_range: [0.01, 500.0]
    max_offset: 0.0        # m; > 0 enables the contact-offset head
    concentration_sees_prior: false  # the concentration head also sees cos(mu_c, -normal) (see ContactHeads)
  prior_concentration: 1.0 # k0 of the prior vMF(-n, k0)
  exact_posterior: true    # false: the paper's (non-unit) posterior mean

optim:
  lr: 1.0e-4               # backbone, attention, heads, reconstruction
  flow_lr: 3.0e-4
  weight_decay: 0.0
  scheduler: cosine        # cosine | plateau | none
  lipschitz_iterations: 5  # normflows update_lipschitz after every optimiser step

hydra:
  run:
    dir: outputs/${hydra:runtime.choices.encoder}_${loss.baseline}_recon${recon}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra:runtime.choices.encoder}_${loss.baseline}_recon${recon}
  job:
    chdir: false

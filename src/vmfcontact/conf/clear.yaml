# Simulated bin clearing (VGN protocol):
#   python -m vmfcontact.clear ckpt=PATH objects=everyday layout=pile rounds=10 sort=score seed=0 out=clear.json
#   python -m vmfcontact.clear policy=oracle objects=blobs      # scripted reference policies: oracle | random
defaults:
  - objects: everyday         # conf/objects/<name>.yaml: the objects dropped in the bin
  - sim: default              # conf/sim/default.yaml: camera (one noisy view per attempt), scene physics
  - gripper: null             # conf/gripper/<name>.yaml; unset: the checkpoint's (policy=model), else franka
  - override hydra/job_logging: stdout
  - _self_

ckpt: null                    # a checkpoint written by train.py (policy=model)
override_gripper: false       # true: run a model with a gripper other than the one it was trained for
stage_density: true           # false: a model trained with stage_flow=stage2 on its flow's evidence alone (ablation)
direction_evidence: flow      # with a stage density, the executed direction is the flow evidence's posterior (as trained; the stage density lowers only the certainty) | combined: the full posterior's (6.3 points less success, everyday piles)
policy: model                 # model | oracle (ground-truth grasps of the live scene) | random
layout: pile                  # pile | packed: how the round's objects are placed
scene: null                   # the earlier name of layout (still accepted, with a warning)
rounds: 10
objects_per_round: 5
sort: score                   # model grasps ranked by score | certainty (total: likelihood and posterior; earlier name: uncertainty) | expected (score x P(error < 15 deg))
top_k: 10                     # the grasp is drawn at random among the top_k best (paper)
pool: 50                      # sort=certainty ranks only the `pool` best-scoring grasps (null: all; see ModelPolicy)
certain_fraction: null        # e.g. 0.5: rank only the more certain half of that pool (models with a flow; see ModelPolicy)
collision_check: true         # drop model grasps whose swept hand hits the observed cloud (false: the paper's protocol)
collision_margin: 0.004       # m: the hand's boxes grown by this in that check (the labels' collision margin)
collision_pregrasp_clearance: 0.02  # m: that check opens the hand to width + this (the labels'); null: fully, as the protocol opens it (85.9 vs 94.1% success, everyday piles)
width_offset: 0.01            # m added to the model's widths: the hand centred half of it further beyond the contact (0: as predicted)
min_score: 0.0                # model grasps below this score are not proposed (the paper only ranks; e.g. 0.5)
seed: 0                       # round r depends only on (seed, r)
device: cpu
out: clear.json               # JSON with the rates, every round and every attempt
frames: null                  # e.g. round0.gif or round0.png: pictures of round `frames_round`'s attempts
frames_round: 0
progress: true
protocol:                     # vmfcontact.sim.clearing.ClearingConfig
  max_consecutive_failures: 2
  lift: 0.1                   # m
  approach_clearance: 0.05    # m: the hand comes in along the approach from this far back
  pregrasp_clearance: null    # the hand opens fully on its way in (VGN); a number (m): min(width + it, full opening)
  max_attempts: 50

hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false

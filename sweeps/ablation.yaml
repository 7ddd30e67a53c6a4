# The Table I grid as a wandb sweep (same 18 cells as `python train.py -m experiment=ablation`):
#   wandb sweep sweeps/ablation.yaml        # prints a sweep id
#   wandb agent <entity>/<project>/<id>     # run on as many machines as you like
# Arguments reach train.py as Hydra overrides (encoder=... loss=... recon=...).
program: train.py
method: grid
project: vmfcontact
metric:
  name: test/ause_ep
  goal: minimize
parameters:
  encoder:
    values: [pointnet2, pointnext, spotr]
  loss:
    values: [cosine, nll, bayes]
  recon:
    values: [false, true]
command:
  - ${env}
  - ${interpreter}
  - ${program}
  - ${args_no_hyphens}

# @package _global_
# The paper's Table I grid, 3 encoders x 3 losses x 2 (recon) = 18 runs, as one Hydra multirun:
#   python train.py -m experiment=ablation                                   # sequential (basic launcher)
#   python train.py -m experiment=ablation hydra/launcher=joblib hydra.launcher.n_jobs=2   # local processes
#   python train.py -m experiment=ablation_slurm                             # SLURM via submitit, DDP per job
# Each job's directory is multirun/<time>/<encoder>_<loss>_recon<bool>; wandb groups/tags by the same keys.
hydra:
  sweeper:
    params:
      encoder: pointnet2,pointnext,spotr
      loss: cosine,nll,bayes
      recon: false,true

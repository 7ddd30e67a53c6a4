# @package _global_
# The paper-scale grid on a SLURM cluster: one job per cell, each on a node's GPUs with DDP.
#   python train.py -m experiment=ablation_slurm hydra.launcher.partition=gpu
defaults:
  - ablation
  - override /hydra/launcher: submitit_slurm
  - override /trainer: ddp
  - _self_

hydra:
  launcher:
    nodes: 1
    tasks_per_node: 4        # = GPUs per job: Lightning's DDP takes one process per GPU from SLURM
    gpus_per_node: 4
    cpus_per_task: 8
    mem_gb: 64
    timeout_min: 1440
trainer:
  devices: 4
data:
  num_workers: 6

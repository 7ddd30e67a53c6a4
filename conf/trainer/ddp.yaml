# Several GPUs (or nodes: set num_nodes and launch with SLURM / torchrun); batch norm synchronised.
defaults:
  - gpu
  - _self_
devices: -1
strategy: ddp
sync_batchnorm: true
num_nodes: 1

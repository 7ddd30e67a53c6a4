# Several GPUs (or nodes: set num_nodes and launch with SLURM / torchrun); batch norm synchronised.
defaults:
  - gpu
  - _self_
devices: -1
# The flow and the FoldingNet head get no gradient before pretrain_steps (and the flow's prior parameters
# none in evaluation-only paths): DDP's reducer must look for unused parameters each step. The alternative,
# adding 0 * (every parameter) to the loss, would run the flow and the folding head during pre-training.
strategy: ddp_find_unused_parameters_true
sync_batchnorm: true
num_nodes: 1

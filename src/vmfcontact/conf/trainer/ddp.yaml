# Several GPUs (or nodes: set num_nodes and launch with SLURM / torchrun); batch norm synchronised.
defaults:
  - gpu
  - _self_
devices: -1
# The flow and the FoldingNet head get no gradient before pretrain_steps: vmfcontact.train turns "ddp" into
# DDPStrategy(find_unused_parameters=True) for models with either (the reducer then looks for unused
# parameters each step; the alternative, 0 * every parameter in the loss, would run both during pre-training).
strategy: ddp
sync_batchnorm: true
num_nodes: 1

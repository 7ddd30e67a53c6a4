# DDP on CPU processes (gloo), e.g. to check a multi-rank run without a GPU:
#   python train.py experiment=smoke trainer=ddp_cpu            (2 processes; trainer.devices=N for N)
# Launched as subprocesses re-running the same command line (Lightning's "ddp", not "ddp_spawn").
defaults:
  - cpu
  - _self_
devices: 2
strategy: ddp_find_unused_parameters_true   # see ddp.yaml: flow and folding are unused before pretrain_steps
sync_batchnorm: false                      # torch's SyncBatchNorm needs CUDA
num_nodes: 1

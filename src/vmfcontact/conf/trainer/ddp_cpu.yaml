# DDP on CPU processes (gloo), e.g. to check a multi-rank run without a GPU:
#   python train.py experiment=smoke trainer=ddp_cpu            (2 processes; trainer.devices=N for N)
# Launched as subprocesses re-running the same command line (Lightning's "ddp", not "ddp_spawn").
defaults:
  - cpu
  - _self_
devices: 2
strategy: ddp                 # see ddp.yaml: unused flow / folding parameters before pretrain_steps are handled
sync_batchnorm: false                      # torch's SyncBatchNorm needs CUDA
num_nodes: 1

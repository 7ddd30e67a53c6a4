# What every trainer shares (cpu.yaml, gpu.yaml and, through them, ddp.yaml / ddp_cpu.yaml set the device).
_target_: lightning.Trainer
accelerator: cpu
devices: 1
max_steps: ${max_steps}
gradient_clip_val: 1.0
precision: 32-true             # 32-true | bf16-mixed (A100/H100) | 16-mixed (a GradScaler; on CPU too, see vmfcontact.train); heads, flow, posterior, losses stay float32
log_every_n_steps: 10
val_check_interval: null        # null: every epoch
check_val_every_n_epoch: 1
inference_mode: false           # the residual flow options (exact / truncated log-det) need autograd in evaluation
enable_progress_bar: true
default_root_dir: ${hydra:runtime.output_dir}

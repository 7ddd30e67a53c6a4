# Offline unless you are logged in (wandb login / WANDB_API_KEY) or WANDB_MODE says otherwise.
_target_: lightning.pytorch.loggers.WandbLogger
project: vmfcontact
name: ${hydra:runtime.choices.encoder}_${loss.baseline}_recon${recon}
group: ${hydra:runtime.choices.encoder}_${loss.baseline}_recon${recon}
tags: ["encoder=${hydra:runtime.choices.encoder}", "loss=${loss.baseline}", "recon=${recon}"]
save_dir: ${hydra:runtime.output_dir}
offline: auto              # auto | true | false

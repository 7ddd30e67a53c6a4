# Training configuration. Groups (encoder/, loss/, flow/, data/, logger/, trainer/, experiment/)
# land with the training issue; `recon` is a plain boolean (a group named true/false breaks Hydra).
recon: false
seed: 0

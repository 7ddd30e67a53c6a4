# @package _global_
# experiment=cpu's recipe on the same 12 everyday shapes, each dropped at a random scale (a uniform draw in
# [0.8, 1.25] per object, sim.scene.scale_range): the labels then hold wider grasps (10.5% wider than 6 cm,
# against 2.2% unscaled), and the width head learns them.
#   python train.py experiment=cpu_scaled
# 240 pile scenes x 2 views generated on the fly (15 min here with 1 worker), then experiment=cpu's 7500 steps.
# The OOD set (blobs, data/cache/cpu_blobs) is generated unscaled, as experiment=cpu makes it, and not here.
# Measured against experiment=cpu (results/cpu/README.md, "Stop 38"): width error on EGAD 3.6 against 7.1 mm,
# clearing success pooled over the six settings unchanged.
defaults:
  - cpu
  - _self_

data:
  data_dir: data/cache/cpu_everyday_scaled${gripper.data_suffix}
  generate:
    ood_objects: null
    sim:
      scene:
        scale_range: [0.8, 1.25]

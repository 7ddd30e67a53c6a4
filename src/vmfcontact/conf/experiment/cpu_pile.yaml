# @package _global_
# experiment=cpu's recipe trained on VGN's household training objects (pile/train, 303 meshes) instead of the
# 12 pybullet_data shapes, as VGN and the detectors it compares train: tested on the held-out pile/test
# objects, the household clearing set. Needs the VGN/GIGA mesh folders (objects=pile_train reads
# $VMFCONTACT_OBJECTS, default ../shared/objects):
#   python train.py experiment=cpu_pile
# 480 pile scenes (2-5 objects) x 2 views, generated on the fly (~8 min with 2 workers: these meshes label
# faster than the everyday shapes), blobs as the OOD test set; then experiment=cpu's 7500 steps.
defaults:
  - cpu
  - _self_

data:
  data_dir: data/cache/cpu_piletrain${gripper.data_suffix}
  generate:
    num_scenes: 480
    objects: pile_train

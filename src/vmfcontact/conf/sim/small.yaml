# A small simulation for smoke runs, tests and the notebook: conf/sim/default.yaml with a 320x240 camera (the
# same field of view), fewer label pairs and ground-truth points, at most 4 objects a scene.
#   python -m vmfcontact.generate sim=small ...      train.py: experiment=smoke (data.generate.sim)
defaults:
  - default
  - _self_

scene:
  max_objects: 4
camera:
  width: 320
  height: 240
  fx: 270.0
  fy: 270.0
labels:
  pairs_per_object: 8
  gt_points: 4000

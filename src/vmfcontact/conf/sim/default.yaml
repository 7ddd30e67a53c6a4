# Simulation options shared by data generation (conf/generate.yaml) and the clearing benchmark (conf/clear.yaml);
# they mirror vmfcontact.sim.pipeline.GenConfig (scene, camera, labels). Override as sim.camera.width=320 etc.
num_views: 1                # views per scene, one file each (scene_000012_v00.npz, ...)
max_points: 20000           # random subset of the cropped cloud; null keeps all
keep_background: true       # keep floor points (point_object_ids = -1)
normal_knn: 30
depth_correction: true      # undo each view's depth scale from the fitted table plane (its true height: z = 0)
scene:
  layout: pile              # pile | packed
  min_objects: 3
  max_objects: 5
  workspace: 0.3            # m, side of the workspace cube [0, 0.3]^3
  bin_size: 0.15            # m, inner side of the drop bin
  remove_bin: true
  time_step: 0.004166666666666667
  max_settle_steps: 1200
  rest_linear: 0.005
  rest_angular: 0.05
  sample_with_replacement: false
  scale_range: null         # [lo, hi]: each object scaled by a uniform draw (VGN: [0.8, 1.0] piles, [0.7, 0.9] packed)
camera:
  width: 640
  height: 480
  fx: 540.0
  fy: 540.0
  cx: null                  # null: width / 2
  cy: null
  near: 0.1
  far: 2.0
  radius_min: 0.48          # spherical cap around target, m
  radius_max: 0.72
  polar_min: 0.0            # rad from vertical
  polar_max: 0.7853981633974483
  target: [0.15, 0.15, 0.0]
  renderer: auto            # auto (EGL where it loads, else TinyRenderer) | egl | tiny
  noise: dex                # dex (GIGA) | none
labels:
  pairs_per_object: 32      # collision-free pairs kept per object (the cut comes after the collision check)
  candidates_per_object: 256
  num_approaches: 12
  max_tilt: 0.19634954084936207        # pi/16
  friction_angle: 0.39269908169872414  # pi/8
  min_width: 0.002
  max_width: null          # m: widest pair kept; null: the gripper's opening (conf/gripper)
  pregrasp_clearance: 0.02  # m: the hand is checked opened to width + this (null: fully; the oracle's, as clearing opens it)
  collision_margin: 0.004   # m: the open hand keeps this far from everything
  approach_clearance: 0.05  # m: the way in (from this far back along the approach) is checked too
  gt_points: 20000

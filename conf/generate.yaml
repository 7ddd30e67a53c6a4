# Simulated training data: python -m vmfcontact.generate out_dir=DIR num_scenes=N objects=SET seed=S workers=W
# Check a dataset:          python -m vmfcontact.generate validate=DIR
defaults:
  - objects: everyday         # conf/objects/<name>.yaml: everyday (in-distribution), blobs (OOD), ...
  - override hydra/job_logging: stdout
  - _self_

out_dir: data/scenes
num_scenes: 16
start_index: 0                # generate scenes start_index .. start_index + num_scenes - 1
seed: 0                       # scene i depends only on (seed, i)
workers: 1                    # worker processes (1: in this process)
validate: null                # a directory: only check its scene files and exit
compress: false               # np.savez_compressed (smaller, slower)
progress: true                # tqdm progress bar

sim:
  num_views: 1                # views per scene, one file each (scene_000012_v00.npz, ...)
  max_points: 20000           # random subset of the cropped cloud; null keeps all
  keep_background: true       # keep floor points (point_object_ids = -1)
  normal_knn: 30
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
    pairs_per_object: 16
    candidates_per_object: 256
    num_approaches: 12
    max_tilt: 0.19634954084936207        # pi/16
    friction_angle: 0.39269908169872414  # pi/8
    min_width: 0.002
    max_width: 0.08
    pregrasp_clearance: 0.02
    gt_points: 20000

hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false

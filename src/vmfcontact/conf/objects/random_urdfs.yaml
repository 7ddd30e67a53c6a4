# All 1000 procedural objects of pybullet_data/random_urdfs (168 has NaN vertices and is rejected with
# a warning). Splits: random_urdfs_train (0-899), random_urdfs_test (900-999).
name: random_urdfs
source: dir
path: "pybullet_data://random_urdfs"
scale: 0.6
start: null
stop: null

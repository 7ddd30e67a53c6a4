# Test split of pybullet_data/random_urdfs: objects 900-999.
name: random_urdfs_test
source: dir
path: "pybullet_data://random_urdfs"
scale: 0.6
start: 900
stop: null

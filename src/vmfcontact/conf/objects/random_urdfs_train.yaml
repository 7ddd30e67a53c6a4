# Training split of pybullet_data/random_urdfs: objects 0-899 (168 is rejected: NaN vertices).
name: random_urdfs_train
source: dir
path: "pybullet_data://random_urdfs"
scale: 0.6
start: null
stop: 900

# Out-of-distribution set: 12 procedural blobs (unions of convex pieces) from pybullet_data/random_urdfs,
# geometrically unlike the everyday set. Scale multiplies the URDFs' own 0.015.
name: blobs
source: dir
path: "pybullet_data://random_urdfs"
scale: 0.6
start: 0
stop: 12

# In-distribution set: 12 everyday shapes shipped with pybullet_data (no extra files needed).
# Scales are chosen so every object is 3-10 cm and graspable by the Franka hand (opening <= 8 cm).
name: everyday
source: items
items:
  - {name: duck, mesh: "pybullet_data://duck_vhacd.obj", scale: 0.04}
  - {name: teddy, mesh: "pybullet_data://teddy2_VHACD_CHs.obj", scale: 0.08}
  - {name: mug, mesh: "pybullet_data://objects/mug_col.obj", scale: 0.7}
  - {name: cube, mesh: "pybullet_data://cube.obj", scale: 0.045}
  - {name: box, mesh: "pybullet_data://cube.obj", scale: [0.03, 0.05, 0.08]}
  - {name: jenga_block, mesh: "pybullet_data://jenga/jenga.obj", scale: [0.075, 0.025, 0.015]}
  - {name: lego, mesh: "pybullet_data://lego/lego_vhacd.obj", scale: 0.15}
  - {name: domino, mesh: "pybullet_data://domino/domino.obj", scale: 1.2}
  - {name: ball, mesh: "pybullet_data://soccerball.obj", scale: 0.055}
  - {name: sphere, mesh: "pybullet_data://sphere_smooth.obj", scale: 0.022}
  - {name: bunny, mesh: "pybullet_data://bunny.obj", scale: 0.04}
  - {name: slab, mesh: "pybullet_data://stone.obj", scale: 0.12}

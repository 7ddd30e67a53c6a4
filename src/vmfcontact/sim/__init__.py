"""Simulation with pybullet: object sets, clutter scenes, noisy views, grasp labels, the clearing benchmark.

Pipeline (``pipeline.generate_scene``; CLI ``python -m vmfcontact.generate``):

1. ``objects``  -- object sets from ``conf/objects/*.yaml`` (pybullet_data items or a folder of URDF/OBJ);
   ``mesh`` turns every mesh into convex pieces (one per OBJ shape, as pybullet collides it), centred
   at its volume centroid, and rejects NaN / empty / absurdly sized meshes with the file named.
2. ``scene``    -- a fresh ``p.DIRECT`` client per scene; pile (dropped into a bin that is then removed)
   or packed (upright, no overlap) layouts; settle until at rest; drop objects that left the workspace.
3. ``camera``   -- poses on a spherical cap, intrinsics K, depth from EGL or TinyRenderer (projection
   built from K, pixel-centre offsets measured per renderer), GIGA "dex" noise, back-projection,
   open3d normals flipped towards the camera.
4. ``labels``   -- ground-truth surface samples; antipodal pairs by exact ray casts against the convex
   pieces; T approaches over 0-180 deg; Franka-hand (``gripper``) collision check at the pre-grasp width.
5. ``vmfcontact.data.scene`` -- the versioned, atomically written ``.npz`` scene file.

Benchmark: ``clearing`` -- VGN's bin-clearing protocol with the free-floating hand (``gripper``): rounds of
piles, one noisy view per attempt, any ``GraspPolicy`` (the model, oracle and random ones live with the
clearing application, ``vmfcontact.clear``; CLI ``python -m vmfcontact.clear``).

Frames and units: world z up, metres; workspace ``[0, 0.3]^3`` with the floor at z = 0; camera poses
camera-to-world with OpenCV axes. Scene i depends only on ``SeedSequence([seed, i])``.

Measured here: pybullet pads convex hulls with a ~1 mm collision margin, so physics contact happens
~1 mm outside the rendered / ground-truth surface; the EGL plugin costs ~0.2 s to load and ~0.3 s for its
first frame in every fresh client, which makes TinyRenderer (``sim.camera.renderer=tiny``) the faster
choice for one view per scene.
"""

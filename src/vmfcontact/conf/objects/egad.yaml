# User-supplied mesh directory (VGN/GIGA/EGAD sets, not part of this repo): egad, the 49 evaluation shapes.
# Point VMFCONTACT_OBJECTS at the folder that holds it (default ../shared/objects, beside the checkout).
# EGAD meshes are in millimetres, ~100 mm cubes of shape; 0.0006 makes them ~6 cm, the narrowest width
# of every one under 7 cm (median 5.6 cm), so the 8 cm Franka hand can close on each. At 0.0008 (8 cm,
# narrowest width median 7.4 cm) only 13% of the visible objects got any grasp label and piles lost objects
# off the bin; at 0.0006, 87% (12 scenes each, seed 7; tests/test_sim_objects.py checks the statistic).
name: egad
source: dir
path: ${oc.env:VMFCONTACT_OBJECTS,../shared/objects}/egad
scale: 0.0006
start: null
stop: null

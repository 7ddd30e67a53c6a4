# User-supplied mesh directory (VGN/GIGA/EGAD sets, not part of this repo): egad.
# Point VMFCONTACT_OBJECTS at the folder that holds it (default ../shared/objects, beside the checkout).
name: egad
source: dir
path: ${oc.env:VMFCONTACT_OBJECTS,../shared/objects}/egad
scale: 0.0008            # EGAD meshes are in millimetres, ~100 mm: 8 cm objects
start: null
stop: null

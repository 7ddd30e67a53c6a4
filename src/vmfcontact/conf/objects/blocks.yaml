# User-supplied mesh directory (VGN/GIGA/EGAD sets, not part of this repo): blocks.
# Point VMFCONTACT_OBJECTS at the folder that holds it (default ../shared/objects, beside the checkout).
name: blocks
source: dir
path: ${oc.env:VMFCONTACT_OBJECTS,../shared/objects}/blocks
scale: 1.0
start: null
stop: null

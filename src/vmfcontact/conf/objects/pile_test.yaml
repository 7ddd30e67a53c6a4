# User-supplied mesh directory (VGN/GIGA/EGAD sets, not part of this repo): pile/test.
# Point VMFCONTACT_OBJECTS at the folder that holds it (default ../shared/objects, beside the checkout).
name: pile_test
source: dir
path: ${oc.env:VMFCONTACT_OBJECTS,../shared/objects}/pile/test
scale: 1.0
start: null
stop: null

# User-supplied mesh directory (VGN/GIGA/EGAD sets, not part of this repo): packed/test.
# Point VMFCONTACT_OBJECTS at the folder that holds it (default ../shared/objects, beside the checkout).
name: packed_test
source: dir
path: ${oc.env:VMFCONTACT_OBJECTS,../shared/objects}/packed/test
scale: 1.0
start: null
stop: null

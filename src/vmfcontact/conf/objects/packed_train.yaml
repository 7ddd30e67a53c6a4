# User-supplied mesh directory (VGN/GIGA/EGAD sets, not part of this repo): packed/train.
# Point VMFCONTACT_OBJECTS at the folder that holds it (default ../shared/objects, beside the checkout).
name: packed_train
source: dir
path: ${oc.env:VMFCONTACT_OBJECTS,../shared/objects}/packed/train
scale: 1.0
start: null
stop: null

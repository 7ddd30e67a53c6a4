# Any folder of URDFs (or OBJs): python -m vmfcontact.generate objects=dir objects.path=/my/ycb objects.scale=1.0
name: dir
source: dir
path: ???
scale: 1.0
start: null
stop: null

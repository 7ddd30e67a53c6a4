# Paper scale: conf/encoder/pointnet2.yaml as it is (every encoder has a _paper and a _tiny form; scale=<name>
# picks encoder_scale/<encoder>_<name>.yaml, and a missing one is a composition error).

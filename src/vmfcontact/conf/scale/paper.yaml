# @package _global_
# Paper-scale widths: the encoder, heads, flow, folding and data files as they are
# (conf/encoder_scale/<encoder>_paper.yaml is empty).

# @package _global_
# Paper-scale widths: the encoder files as they are.

# @package _global_
# Tiny widths for smoke runs and tests: conf/encoder_scale/<encoder>_tiny.yaml is applied on top of the encoder.

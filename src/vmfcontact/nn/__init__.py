"""Networks: point encoders and the geometric self-attention."""

from vmfcontact.nn.attention import GeometricSelfAttention
from vmfcontact.nn.encoders import (
    EncoderOutput,
    PointEncoder,
    PointNet2Encoder,
    PointNeXtEncoder,
    SPoTrEncoder,
)

__all__ = [
    "EncoderOutput",
    "GeometricSelfAttention",
    "PointEncoder",
    "PointNet2Encoder",
    "PointNeXtEncoder",
    "SPoTrEncoder",
]

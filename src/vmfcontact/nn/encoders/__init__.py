"""Point encoders with one interface: ``forward(xyz (B, N, 3)) -> EncoderOutput``."""

from vmfcontact.nn.encoders.base import EncoderOutput, PointEncoder
from vmfcontact.nn.encoders.pointnet2 import PointNet2Encoder
from vmfcontact.nn.encoders.pointnext import PointNeXtEncoder
from vmfcontact.nn.encoders.spotr import SPoTrEncoder

__all__ = ["EncoderOutput", "PointEncoder", "PointNet2Encoder", "PointNeXtEncoder", "SPoTrEncoder"]

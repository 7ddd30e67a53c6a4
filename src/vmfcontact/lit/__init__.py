"""Lightning wrappers: the training module."""

from vmfcontact.lit.module import VmfContactModule

__all__ = ["VmfContactModule"]

"""Deformation transfer of key-frame details onto low-frequency poses (Chen et al. 3.3)."""

from .deformation import DeformationTransfer, deformation_transfer, reimpose_low_frequencies

__all__ = [
    "DeformationTransfer",
    "deformation_transfer",
    "reimpose_low_frequencies",
]

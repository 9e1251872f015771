"""Synthetic XMT stacks of granular beds with ground truth.

Public API
----------
CASES           named cases: sphere-bed-A/B/C (spheres in a 10 mm cylinder), sand-250, sand-300
make_case       case name -> (stack: uint16 DataArray [z, y, x], truth: Dataset)
write_case      case name -> ``stack.tif`` + ``truth.nc`` in a folder
finney_centres  Finney's measured random dense packing (4021 centres, radius 1)
scan            the forward model (``scan.forward_model``) of a lab XMT scan

The command line ``lbdem synth`` calls :func:`write_case`.
"""

from . import scan
from ._cases import CASES, make_case, write_case
from ._finney import finney_centres

__all__ = ["CASES", "make_case", "write_case", "finney_centres", "scan"]

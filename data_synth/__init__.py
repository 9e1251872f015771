"""Synthetic XMT stacks of granular beds with ground truth.

Public API
----------
CASES           named cases: sphere-bed-A/B/C (spheres in a 10 mm cylinder), sand-250, sand-300
make_case       case name -> (stack: uint16 DataArray [z, y, x], truth: Dataset)
write_case      case name -> ``stack.tif`` + ``truth.nc`` in a folder
finney_centres  Finney's measured random dense packing (4021 centres, radius 1)
scan            the forward model (``scan.forward_model``) of a lab XMT scan

The command line ``lbdem synth`` calls :func:`write_case`.

Cases (defaults)
----------------
sphere-bed-A/B/C  glass spheres d = 2 / 1 / 0.3 mm in a cylinder of 10 mm inner
                  diameter, wall 0.5 mm, at 16 / 12 / 10 voxels per d; frictionless
                  gravity-biased relaxation packing without overlap (gap >= 0.5 % of r);
                  the image is the full cross-section over a z window of 10 / 10 / 8 d
                  that starts 2 d above the floor and ends ~4 d below the free surface
                  (attrs ``floor_z``, ``bed_top_z``, ``subvolume``).  Mean porosity
                  within 0.01 of Benyahia-O'Neill (benchmarks/results/synth.md).
sand-250/300      convex, angular, elongated grains (Laguerre cell x random polyhedron),
                  mean equivalent diameter 250 / 300 um at 20 / 24 voxels per d
                  (voxel 12.5 um), log-normal spread 0.20 / 0.28, target porosity
                  0.40 (any 0.2-0.7, met to one voxel); cube, no container.
finney            cube of Finney's measured packing, d = 1 mm at 16 voxels per d.

Truth layout (``truth.nc``)
---------------------------
labels (z, y, x) int32     0 pore, 1..N grains, -1 container wall, -2 outside the sample
pore (z, y, x) bool        True only for pore inside the sample
grain_id (grain)           label value of each row
centre (grain, xyz)        whole-grain centroid (x, y, z), m, image frame (voxel i's
                           centre at (i + 0.5) dx); may lie outside the image for cut grains
volume (grain)             whole-grain volume, m^3 (analytic for spheres)
volume_in_image (grain)    voxel volume inside the image, m^3 (volume_in_image / volume
                           = fraction inside, for "at least half inside" scoring)
equivalent_diameter        (6 V / pi)^(1/3), m
orientation (grain, wxyz)  quaternion body -> lab, body axes = principal axes in
                           ascending moment order (identity for spheres)
radius (grain)             spheres only, m
principal_moments, aspect_ratio   sand only (per unit density, m^5; sqrt of the
                           largest / smallest variance)
attrs                      case, seed, voxel_size (dz, dy, dx), porosity (pore / sample
                           volume inside the container), container_kind ("cylinder" or
                           "none"), container_centre_xy, container_inner_radius,
                           container_wall_thickness, scan_* (every forward-model
                           setting, levels scan_level_*), generation details.
The stack (``stack.tif``) carries only case, seed, voxel size and the scan_* settings
(JSON in its ImageJ ``Info``), no truth, so that segmentation stays blind.
"""

from . import scan
from ._cases import CASES, make_case, write_case
from ._finney import finney_centres

__all__ = ["CASES", "make_case", "write_case", "finney_centres", "scan"]

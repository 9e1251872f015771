"""lbdem: from an X-ray micro-tomography image of a granular bed to its permeability.

Stages (one module per concern):

- :mod:`lbdem.io`        read CT stacks (TIFF, slices, RAW, HDF5, NetCDF, npy); atomic writes
- :mod:`lbdem.segment`   grey stack -> labelled grains and pore image
- :mod:`lbdem.grains`    labelled grains -> grain-shape library for the DEM
- :mod:`lbdem.dem`       rigid-body DEM packings (vacuum, plug flow, LBM fluid)
- :mod:`lbdem.lbm`       D3Q19 lattice Boltzmann on fluid voxels only -> permeability
- :mod:`lbdem.analysis`  porosity profiles, Kozeny-Carman and other comparisons
- :mod:`lbdem.references` published reference values and closed-form solutions

Conventions: arrays from CT stacks are indexed ``[z, y, x]``; voxel ``i``'s centre is
at ``(i + 0.5) * dx``; positions and vectors are ``(x, y, z)`` in metres; quaternions
``(w, x, y, z)``; boolean images have True = pore; label images 0 = pore.
"""

from .errors import LbdemError

__all__ = ["LbdemError", "__version__"]
__version__ = "0.1.0"

"""Options shared by every command that reads a stack."""

from __future__ import annotations


def add_stack_options(parser):
    """Add the stack-reading options: --voxel-size, --shape, --dtype, --byte-order, --dataset."""
    g = parser.add_argument_group("reading the stack")
    g.add_argument("--voxel-size", type=float, nargs="+", metavar="M", default=None,
                   help="voxel size in m: one value (isotropic) or three (dz dy dx); "
                        "overrides the file's metadata")
    g.add_argument("--shape", type=int, nargs=3, metavar=("Z", "Y", "X"), default=None,
                   help="shape of a RAW file, in voxels")
    g.add_argument("--dtype", default=None,
                   help="element type of a RAW file (uint8, uint16, int16, float32, ...)")
    g.add_argument("--byte-order", choices=["little", "big"], default="little",
                   help="byte order of a RAW file")
    g.add_argument("--dataset", default=None,
                   help="HDF5 dataset path or NetCDF variable name to read")
    return g


def read_stack_from_args(path, args, **kwargs):
    """Call :func:`lbdem.io.read_stack` with the options of :func:`add_stack_options`."""
    from ..io import read_stack

    vs = args.voxel_size
    if vs is not None and len(vs) == 1:
        vs = vs[0]
    return read_stack(path, voxel_size=vs, shape=args.shape, dtype=args.dtype,
                      byte_order=args.byte_order, dataset=args.dataset, **kwargs)

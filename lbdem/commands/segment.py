"""``lbdem segment``: CT stack -> labelled grains, pore image and grain table (seg.h5)."""

from __future__ import annotations

HELP = "segment a grey-level CT stack into grains, pore, container wall and outside -> seg.h5"
DESCRIPTION = (
    "Denoise (light Gaussian by default; median, TV, bilateral, non-local means as options), "
    "mask a cylindrical container wall and the outside of "
    "the sample (found automatically), remove radial cupping, threshold at the level that "
    "keeps the solid fraction carried by the grey levels, clean specks and closed holes, "
    "and split touching grains (distance transform, h-maxima markers, watershed). Writes "
    "seg.h5: labels (0 pore, 1..N grains, -1 wall, -2 outside), pore, voxel size (m), the "
    "grain table (SI units) and every option used; optionally the bed's porosity profiles "
    "as NetCDF (lbdem.analysis.porosity_profiles)."
)


def add_arguments(p):
    from ._common import add_stack_options

    from ..segment import CONTAINERS, FILTERS, SPLITS

    p.add_argument("stack", help="CT stack (.tif, TIFF slices, .raw, .mhd, .h5, .nc, .npy)")
    p.add_argument("--out", required=True, help="output segmentation file (seg.h5)")
    g = p.add_argument_group("segmentation")
    g.add_argument("--filter", choices=FILTERS, default="gaussian",
                   help="denoising filter: gaussian (default, sigma = size/3 voxels: the most accurate with the volume-preserving threshold), median, tv; nlmeans/bilateral are slow")
    g.add_argument("--filter-size", type=float, default=None, metavar="VOXELS",
                   help="filter window, voxels (gaussian: sigma = size/3; default: 2, or 3 when the estimated contrast-to-noise ratio is low, see lbdem.segment.estimate_cnr)")
    g.add_argument("--container", choices=CONTAINERS, default="auto",
                   help="mask a cylindrical container wall and the outside (auto: if found)")
    g.add_argument("--no-cupping", action="store_true",
                   help="do not fit and remove a radial variation (cupping) of the grey levels")
    g.add_argument("--threshold", choices=["volume", "otsu"], default="volume",
                   help="volume: keep the solid fraction of the grey levels; otsu: plain Otsu")
    g.add_argument("--split", choices=SPLITS, default="hmax",
                   help="marker finder for splitting touching grains (hmax or porespy's SNOW)")
    g.add_argument("--h", type=float, default=0.2, metavar="VOXELS",
                   help="dynamics a distance-map maximum needs to seed a grain, voxels")
    g.add_argument("--dt-sigma", type=float, default=1.0, metavar="VOXELS",
                   help="Gaussian smoothing of the distance map, voxels")
    g.add_argument("--min-size", type=int, default=None, metavar="VOXELS",
                   help="solid specks smaller than this become pore, voxels (default: automatic)")
    g.add_argument("--hole-size", type=int, default=None, metavar="VOXELS",
                   help="closed pore cavities smaller than this become solid, voxels (default: as --min-size)")
    g.add_argument("--wall-margin", type=float, default=None, metavar="VOXELS",
                   help="layer next to the wall left out of the grey-level statistics, voxels (default 3)")
    g.add_argument("--no-areas", action="store_true",
                   help="skip surface areas and sphericities (marching cubes per grain)")
    o = p.add_argument_group("porosity profiles")
    o.add_argument("--profiles", default=None, metavar="NC",
                   help="also write the porosity profiles (axial, radial, central) to this NetCDF file")
    o.add_argument("--grain-diameter", type=float, default=None, metavar="M",
                   help="grain diameter for the profiles, m (default: median equivalent diameter)")
    o.add_argument("--margin", type=float, default=None, metavar="M",
                   help="central-region margin of the profiles, m (default: two grain diameters)")
    p.add_argument("--quiet", action="store_true", help="no progress report")
    add_stack_options(p)


def run(args):
    import resource
    import time

    from ..progress import Progress
    from ..segment import seg_profiles, segment, write_seg
    from ._common import read_stack_from_args

    import numba  # noqa: F401  (heavy libraries first: the memory report counts the data only)
    import scipy.ndimage  # noqa: F401
    import skimage.segmentation  # noqa: F401

    rss0 = _rss_bytes()
    t0 = time.perf_counter()
    stack = read_stack_from_args(args.stack, args)
    stack.attrs.setdefault("source", str(args.stack))
    prog = Progress("segment", total=6, enabled=not args.quiet)
    ds = segment(stack, filter=args.filter, filter_size=args.filter_size, container=args.container,
                 cupping=not args.no_cupping, threshold=args.threshold, min_size=args.min_size,
                 hole_size=args.hole_size, split=args.split, h=args.h, dt_sigma=args.dt_sigma,
                 wall_margin=args.wall_margin, areas=not args.no_areas, progress=prog)
    ds.attrs["source"] = str(args.stack)
    write_seg(ds, args.out)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # bytes (Linux: kB)
    nvox = int(ds["labels"].size)
    prog.close(f"{ds.attrs['n_grains']} grains, porosity {ds.attrs['porosity']:.4f}, "
               f"{time.perf_counter() - t0:.1f} s, peak memory {peak / 2**20:.0f} MiB "
               f"({(peak - rss0) / nvox:.0f} B/voxel above the {rss0 / 2**20:.0f} MiB of the libraries)")
    msg = f"{args.out}: {ds.attrs['n_grains']} grains, porosity {ds.attrs['porosity']:.4f}"
    if args.profiles:
        from ..io import write_netcdf

        prof = seg_profiles(ds, grain_diameter=args.grain_diameter, margin=args.margin)
        prof.attrs["source"] = str(args.out)
        write_netcdf(prof, args.profiles)
        msg += (f"; {args.profiles}: mean porosity {prof.attrs['mean_porosity']:.4f}, "
                f"central {prof.attrs['central_porosity']:.4f}")
    print(msg)
    return 0


def _rss_bytes():
    """Current resident memory of this process, bytes (Linux /proc; 0 elsewhere)."""
    try:
        with open("/proc/self/statm") as fh:
            import os

            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0

"""``lbdem synth``: write a synthetic XMT stack with its ground truth."""

from __future__ import annotations

HELP = "write a synthetic XMT stack (stack.tif) and its ground truth (truth.nc)"
DESCRIPTION = (
    "Generate a synthetic XMT scan of a granular bed whose true answer is known: "
    "sphere beds in a 10 mm cylinder (seed study cases A, B, C) or sand-like grains in a "
    "cube. Writes DIR/stack.tif (uint16, voxel size in the ImageJ metadata) and "
    "DIR/truth.nc (labels, pore image, grain table, all settings)."
)

_CASES = ["sphere-bed-A", "sphere-bed-B", "sphere-bed-C", "sand-250", "sand-300", "finney"]


def add_arguments(parser):
    parser.add_argument("--case", required=True, choices=_CASES, help="which synthetic case")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    parser.add_argument("--seed", type=int, default=0, help="random seed (same seed, same bytes)")
    parser.add_argument("--size", type=int, default=None, metavar="N",
                        help="voxels per side: sand cube side, or sphere-bed image width across "
                             "the container (the voxel size in m follows); default: the case's")
    parser.add_argument("--porosity", type=float, default=None, metavar="P",
                        help="sand cases: target porosity (pore volume / sample volume, "
                             "dimensionless; 0.40 when not given)")
    g = parser.add_argument_group("scan (forward model)")
    g.add_argument("--sigma", type=float, default=1.0,
                   help="Gaussian point-spread sigma, in voxels")
    g.add_argument("--cnr", type=float, default=5.0,
                   help="contrast-to-noise ratio (grain-pore contrast / noise sigma, "
                        "dimensionless; inf = no noise)")
    g.add_argument("--cupping", type=float, default=0.10,
                   help="beam-hardening cupping: relative darkening on the rotation axis "
                        "(fraction, dimensionless)")
    g.add_argument("--rings", type=int, default=0,
                   help="number of ring artefacts (count)")


def run(args) -> int:
    import data_synth

    scan = {"sigma": args.sigma, "cnr": args.cnr, "cupping": args.cupping, "rings": args.rings}
    sp, tp = data_synth.write_case(args.case, args.out, seed=args.seed, size=args.size,
                                   porosity=args.porosity, scan=scan, progress=True)
    print(f"wrote {sp} and {tp}")
    return 0

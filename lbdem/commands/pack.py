"""``lbdem pack``: settle grains with the DEM and write ``packing.h5``."""

from __future__ import annotations

HELP = "pack grains (library.h5 or YAML particle spec) with the DEM; writes packing.h5"
DESCRIPTION = (
    "Settle grains from SOURCE (a grain library from `lbdem grains` or a YAML particle spec, "
    "see config/particles/) into a container with the DEM, in vacuum or against an upward "
    "Stokes plug flow, and write packing.h5 (per grain: shape id, centroid (x, y, z) m, "
    "quaternion (w, x, y, z) body->lab, velocity m/s, angular velocity rad/s, at the final time "
    "and every --output-interval s). Settings come from config/dem_default.yaml's defaults, "
    "then --config FILE, then the options below."
)


def add_arguments(parser):
    from ..dem.scenes import SCENES

    def first_line(f):
        return ((f.__doc__ or "").strip().splitlines() or [""])[0].rstrip(".")

    parser.add_argument("source", metavar="SOURCE", help="library.h5 or particle spec *.yaml")
    parser.add_argument("--scene", choices=list(SCENES), default="vacuum",
                        help="packing process (the scenes registered in lbdem.dem.scenes): "
                             + "; ".join(f"{n}: {first_line(f)}" for n, f in SCENES.items()))
    parser.add_argument("--out", required=True, metavar="FILE", help="output packing.h5")
    parser.add_argument("--config", metavar="FILE", default=None,
                        help="YAML settings over the defaults (keys as in config/dem_default.yaml, SI units)")
    parser.add_argument("--seed", type=int, default=None, help="random seed (positions, orientations, order)")
    parser.add_argument("--density", type=float, default=None, metavar="KG_M3",
                        help="grain density in kg/m^3 (overrides the spec's; library default: "
                             "the config's density, 2650)")
    parser.add_argument("--count", type=_count, default=None, metavar="N|auto",
                        help="library source: number of grains, drawn cyclically from the library's whole grains "
                             "(not cut by the image border; all when none is); "
                             "auto: the imaged bed's solid volume in grains, edge-corrected size "
                             "distribution (needs --container-from; lbdem.dem.bedspec)")
    parser.add_argument("--container-from", metavar="SEG", default=None,
                        help="seg.h5 the library came from: pack into its container (cylinder of the "
                             "fitted inner diameter; none found: box of the image's sides, periodic in x, y)")
    parser.add_argument("--threads", type=int, default=None, help="numba threads of the DEM (default: the config's)")
    parser.add_argument("--round-as-spheres", type=float, default=None, metavar="TOL",
                        help="library source: pack grains whose largest / smallest principal moment is below "
                             "1 + TOL as analytic spheres of equal volume (exact, ~10x faster contacts; "
                             "segmented spheres: 1.02-1.07 at 16 voxels per d)")
    parser.add_argument("--container", choices=["box", "periodic", "cylinder"], default=None,
                        help="container kind")
    parser.add_argument("--diameter", type=float, default=None, metavar="M",
                        help="cylinder inner diameter in m")
    parser.add_argument("--size", type=float, nargs="+", default=None, metavar="M",
                        help="box lateral sides lx ly in m (periodic box: lx ly lz)")
    parser.add_argument("--periodic-lateral", action="store_true", default=None,
                        help="box: periodic in x and y")
    parser.add_argument("--insertion", choices=["groups", "rain", "as_segmented"], default=None,
                        help="insertion mode (groups of --group-size, all at once, or as segmented)")
    parser.add_argument("--group-size", type=int, default=None, help="grains per inserted group")
    parser.add_argument("--friction", type=float, default=None, help="Coulomb friction coefficient (1)")
    parser.add_argument("--restitution", type=float, default=None, help="normal restitution coefficient (1)")
    parser.add_argument("--sleep-depth", default=None, metavar="D|off",
                        help="hold resting grains more than D mean diameters below the lowest moving grain "
                             "fixed until the last group is in (lbdem/dem/sleep.py); off: never")
    parser.add_argument("--t-max", type=float, default=None, metavar="S", help="time limit of the settling in s")
    parser.add_argument("--dt", type=float, default=None, metavar="S", help="DEM time step in s (default: stable)")
    parser.add_argument("--output-interval", type=float, default=None, metavar="S",
                        help="trajectory frame interval in s (0: final state only)")
    parser.add_argument("--superficial-velocity", type=float, default=None, metavar="M_S",
                        help="plug: upward superficial fluid velocity in m/s (default 0.5 u_mf)")
    parser.add_argument("--fluid-density", type=float, default=None, metavar="KG_M3",
                        help="plug: fluid density in kg/m^3")
    parser.add_argument("--viscosity", type=float, default=None, metavar="PA_S",
                        help="plug: dynamic viscosity in Pa s")
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    from ._common import add_checkpoint_options

    add_checkpoint_options(
        parser, "checkpoints (long packings)",
        every_help="seconds (s) of wall time between two checkpoints of the running scene, written "
                   "atomically to OUT.ckpt.h5 beside --out; removed when the packing is written",
        resume_help="continue from OUT.ckpt.h5 if it exists (porosity within the DEM validation's "
                    "0.02; contacts restart without their tangential springs)")


def _count(text):
    import argparse

    if text == "auto":
        return text
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"give a number of grains or auto, got {text!r}") from None


def config_from_args(args):
    """Settings dict from --config and the options (None = not given)."""
    import yaml

    from ..errors import InputError

    cfg = {}
    if args.config:
        try:
            with open(args.config) as f:
                cfg = yaml.safe_load(f) or {}
        except FileNotFoundError:
            raise InputError(f"{args.config}: config file not found") from None
        except yaml.YAMLError as exc:
            raise InputError(f"{args.config}: not valid YAML ({' '.join(str(exc).split())})") from None
        if not isinstance(cfg, dict):
            raise InputError(f"{args.config}: the config must be a mapping of settings")
        cfg = cfg.get("dem", cfg)  # allow a workflow config with a dem: section

    def put(section, key, value):
        if value is not None:
            if section:
                cfg.setdefault(section, {})[key] = value
            else:
                cfg[key] = value

    put("container", "kind", args.container)
    put("container", "diameter", args.diameter)
    put("container", "size", args.size)
    put("container", "periodic_lateral", args.periodic_lateral)
    put("insertion", "mode", args.insertion)
    put("insertion", "group_size", args.group_size)
    put("material", "friction", args.friction)
    put("material", "restitution", args.restitution)
    put("stop", "t_max", args.t_max)
    sd = getattr(args, "sleep_depth", None)
    if sd is not None:
        if str(sd).lower() in ("off", "none", "null"):
            cfg.setdefault("sleep", {})["depth"] = None
        else:
            try:
                cfg.setdefault("sleep", {})["depth"] = float(sd)
            except ValueError:
                raise InputError(f"--sleep-depth {sd!r}: give a number of mean diameters or 'off'") from None
    put(None, "dt", args.dt)
    put(None, "threads", getattr(args, "threads", None))
    put("output", "interval", args.output_interval)
    put("plug", "superficial_velocity", args.superficial_velocity)
    put("plug", "fluid_density", args.fluid_density)
    put("plug", "viscosity", args.viscosity)
    return cfg


def run(args):
    import sys
    import warnings

    from ..dem.scenes import merge_config
    from ..dem.sources import read_source
    from ..errors import ParameterError
    from ..pack import pack
    from ..packing import write_packing

    cfg = config_from_args(args)
    density = args.density
    if density is None and not str(args.source).lower().endswith((".yaml", ".yml")):
        density = merge_config(cfg)["density"]  # a library stores no density
    spec = None
    if args.count == "auto" and not args.container_from:
        raise ParameterError("--count auto needs --container-from seg.h5 (the segmentation the library came from)")
    if args.container_from:
        from ..dem.bedspec import bed_spec_from_segmentation

        spec = bed_spec_from_segmentation(args.container_from, args.source)
        if args.container is None:
            cfg["container"] = {**cfg.get("container", {}), **spec.container}
    source = read_source(args.source, density=density, count=None if args.count == "auto" else args.count)
    if args.round_as_spheres:
        from ..dem.bedspec import round_grains_as_spheres

        source, n_sph = round_grains_as_spheres(source, args.round_as_spheres)
        print(f"lbdem pack: {n_sph} of {len(source.shapes)} library grains packed as analytic spheres "
              f"(moment anisotropy <= {args.round_as_spheres:g})")
    if args.count == "auto":
        source.counts = spec.counts.copy()
        source.segmented_positions = source.segmented_quaternions = None
        m = spec.info.get("lateral_tiles", 1)
        tiles = f" x {m}x{m} lateral tiles" if m > 1 else ""
        print(f"lbdem pack: count auto: {spec.count} grains = {spec.solid_volume:.4g} m^3 of imaged solid{tiles} / "
              f"{spec.mean_volume:.4g} m^3 mean library grain ({spec.info['library_grains_drawn']} whole "
              f"library grains, edge-corrected weights); container {spec.container}; imaged bed height "
              f"{spec.image_height:.4g} m, porosity {spec.image_porosity:.4f}")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        from ..dem.checkpoint import checkpoint_path
        from ._common import checkpoint_options

        packing = pack(source, args.scene, cfg, seed=args.seed, progress=not args.quiet,
                       **checkpoint_options(args, args.out, checkpoint_path))
    for w in caught:
        print(f"lbdem pack: warning: {w.message}", file=sys.stderr)
    if spec is not None:
        packing.settings["bed_spec"] = spec.info
    write_packing(args.out, packing)
    from ..dem.checkpoint import checkpoint_path

    checkpoint_path(args.out).unlink(missing_ok=True)  # the packing is written: no resume needed
    s = packing.settings
    msg = (f"{packing.n_particles} grains, {s['stop_reason']} at t = {packing.time:.4g} s, "
           f"{s['steps']} steps of {s['dt']:.3g} s, {s['wall_time_run_s']:.1f} s wall, "
           f"max overlap {100 * s['final_max_overlap_over_d']:.3f} % of d")
    if "u_mf" in s:
        msg += f", U = {s['superficial_velocity']:.4g} m/s = {s['u_over_umf']:.2f} u_mf"
    print(f"lbdem pack: {msg} -> {args.out}")
    return 0

"""Packing scenes: container + particle source + insertion schedule + external forces + stop.

A *scene* (:class:`Scene`) is data; :func:`run_scene` runs any scene the same way:

1. build the container (box with a floor, laterally periodic or not; fully periodic
   box; cylinder with a flat floor) and the DEM :class:`lbdem.dem.Simulation`;
2. loop in chunks of ``stop.check_interval`` s: insert the next group when the
   :class:`lbdem.dem.insertion.Inserter` says so, call the force model's
   ``before_chunk(sim)`` hook if it has one, step, record a trajectory frame every
   ``output.interval`` s, check stability and the stop criterion;
3. return a :class:`lbdem.packing.Packing` with every setting and the stop reason.

Scenes
------
``vacuum``
    Gravity and contacts only.
``plug``
    Adds :class:`lbdem.dem.drag.PlugFlow` (uniform upward Stokes plug flow: drag with
    Schiller-Naumann and Di Felice voidage corrections, buoyancy, rotational drag).
    No lattice is allocated.
``fluid``
    Grains settling in the LBM fluid (:mod:`lbdem.dem.fluid_scene`): its forces object
    advances a :class:`lbdem.coupling.engine.CoupledSimulation` one LB step every
    ``n_sub`` DEM steps with the grains held at the DEM's state and returns the
    momentum-exchange force and torque plus buoyancy; ``needs_lattice = True``; settings
    in the ``fluid`` section.  Other scenes register with ``register_scene(name,
    factory)``: ``lbdem pack --scene`` offers exactly the registered scenes
    (:func:`scene_names`).

Stop criterion (after the last grain is in)
    At rest when the mean kinetic energy per grain (translational + rotational) is
    below ``ke_rel * m g d`` and the fastest grain is slower than
    ``speed_rel * sqrt(g d)`` (``m``, ``d`` the mean grain mass and diameter), both
    without interruption for ``rest_window * sqrt(d / g)``; else at the time limit
    ``t_max`` (the stop reason says which).  Defaults: ``1e-5 m g d``,
    ``0.05 sqrt(g d)`` (5 mm/s for 1 mm grains: a lone grain rolling on a flat floor
    without rolling resistance never stops, and holds the stricter 1 mm/s off for
    ever), 2 ``sqrt(d / g)`` (20 ms).

Sleeping grains (``sleep.depth``, off by default)
    Resting grains more than ``depth`` mean diameters below the lowest moving grain are
    held fixed while the groups are poured and woken for the final rest test
    (:mod:`lbdem.dem.sleep`; the packing's ``settings["sleep"]`` says how many
    grain-steps slept).

Stability
    The engine's guard (:meth:`lbdem.dem.Simulation.check_stability`: energy growth
    beyond the work of gravity and the external forces, or NaN) raises
    :class:`lbdem.errors.StabilityError` naming the time step and the stiffness;
    the runner checks for a non-finite state after every chunk as well.  The
    default stiffness is set for the estimated bed height (solid fraction 0.5), not
    the container height with its insertion space.
"""

from __future__ import annotations

import copy
import math
import time as _time
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError, StabilityError
from ..packing import Packing
from .walls import Container

__all__ = ["DEFAULTS", "SCENES", "Scene", "StopCriterion", "build_container", "merge_config", "plug",
           "register_scene", "run_scene", "scene_names", "vacuum"]

#: Defaults of every setting (mirrored, with comments, in config/dem_default.yaml). SI units.
#: ``threads: auto`` uses every numba thread once the grains in the scene carry this many
#: level-set surface nodes in all (e.g. 100 grains of 500 nodes), or from 20000 grains
AUTO_THREADS_NODES = 50000

DEFAULTS = {
    "seed": 0,
    "density": 2650.0,               # kg/m^3, grains of a library source (library.h5 stores none)
    "gravity": 9.81,                 # m/s^2, along -z
    "dt": None,                      # s; None = the engine's stable default
    "threads": "auto",               # numba threads of the DEM: int, or auto (all from 20000 grains or
                                     # AUTO_THREADS_NODES level-set surface nodes, else 1)
    "material": {
        "law": "hertz",              # hertz | linear
        "youngs_modulus": None,      # Pa; None = engine default (settled overlap < 0.5 % d)
        "poisson": 0.25,
        "stiffness": None,           # N/m (linear law); None = engine default
        "restitution": 0.5,
        "friction": 0.3,
        "rolling_friction": 0.0,
        "wall_friction": None,       # friction against the container; None = friction
    },
    "container": {
        "kind": "cylinder",          # box | periodic | cylinder
        "diameter": 10.0e-3,         # m (cylinder)
        "size": None,                # m, [lx, ly] (box) or [lx, ly, lz] (periodic); None = 6 d
        "periodic_lateral": False,   # box: periodic in x and y
        "height": None,              # m; None = bed height estimate + insertion space
    },
    "insertion": {
        "mode": "groups",            # groups | rain | as_segmented
        "group_size": 10,
        "drop_height": 1.0,          # gap bed top -> insertion layer, in mean diameters
        "rest_speed": 0.1,           # next group when the last is slower, in sqrt(g d)
        "max_interval": 0.5,         # s, next group at the latest
        "gap": 0.1,                  # site spacing margin, fraction of a bounding diameter
        "jitter": 0.25,              # site jitter, fraction of a bounding radius
        "separate_tol": 0.005,       # as_segmented: separate until overlap < this x d
    },
    "stop": {
        "ke_rel": 1.0e-5,            # mean KE per grain below ke_rel * m g d
        "speed_rel": 0.05,           # and max speed below speed_rel * sqrt(g d)
        "t_max": 10.0,               # s, time limit
        "check_interval": 2.0e-3,    # s between insertion/stop checks
        "min_time": 0.0,             # s, never stop before
        "rest_window": 2.0,          # both must hold this long, in sqrt(d / g)
    },
    "output": {"interval": 0.05},    # s between trajectory frames (0 = final state only)
    "sleep": {                       # resting grains deep in the bed held fixed (lbdem/dem/sleep.py)
        "depth": None,               # mean diameters below the lowest moving grain; None = off
        "speed": 0.05,               # slow below this, in sqrt(g d)
        "window": 2.0,               # slow for this long, in sqrt(d / g)
    },
    "plug": {
        "superficial_velocity": None,  # m/s upward; None = u_over_umf * u_mf
        "u_over_umf": 0.5,
        "fluid_density": 1000.0,     # kg/m^3
        "viscosity": 1.0e-3,         # Pa s
        "closure": "di_felice",      # di_felice | richardson_zaki
        "voidage_cell": 4.0,         # node spacing of the local voidage, in mean diameters
    },
    "fluid": {                       # scene fluid: the LBM fluid (lbdem/dem/fluid_scene.py)
        "density": 1000.0,           # kg/m^3
        "viscosity": 1.0e-3,         # Pa s (dynamic)
        "voxels_per_diameter": 10.0,  # lattice spacing = mean equivalent diameter / this
        "tau": None,                 # None = lattice Mach 0.05 at the grains' largest speed (0.515-1);
                                     # a number: the largest (the LB step is n whole DEM steps)
        "precision": "float64",      # float64 | float32
        "map_tolerance": 0.01,       # voxels: a grain moved less stays where it was mapped (0 = re-map all)
        "threads": "auto",           # numba threads of the LB steps: int, or auto (all; 1 when oversubscribed)
    },
}


def merge_config(config, defaults=None):
    """Deep-merge ``config`` over :data:`DEFAULTS`; unknown keys are refused.

    Raises
    ------
    ParameterError
        For a key that is not a setting (the message names it).
    """
    base = copy.deepcopy(DEFAULTS if defaults is None else defaults)

    def rec(b, c, where):
        for k, v in (c or {}).items():
            if k not in b:
                raise ParameterError(f"unknown setting {where}{k!r}; known: {', '.join(sorted(b))}")
            if isinstance(b[k], dict) and isinstance(v, dict):
                rec(b[k], v, f"{where}{k}.")
            else:
                b[k] = v
    rec(base, config, "")
    return base


@dataclass
class StopCriterion:
    """At rest: mean KE per grain < ``ke_rel m g d`` and max speed < ``speed_rel sqrt(g d)``; or ``t_max``."""

    ke_rel: float
    speed_rel: float
    t_max: float
    check_interval: float
    min_time: float = 0.0
    rest_window: float = 0.0

    def thresholds(self, m, d, g):
        """(kinetic energy per grain in J, speed in m/s)."""
        return self.ke_rel * m * g * d, self.speed_rel * math.sqrt(g * d)


@dataclass
class Scene:
    """One packing process (module docstring)."""

    name: str
    container: Container
    inserter: object
    stop: StopCriterion
    forces: object = None
    needs_lattice: bool = False
    info: dict = field(default_factory=dict)


#: registered scenes: name -> factory(source, cfg, container, rng) -> Scene
SCENES = {}


def register_scene(name, factory):
    """Make ``factory(source, cfg, container, rng) -> Scene`` available as scene ``name``.

    ``container`` is the :class:`lbdem.dem.walls.Container`, ``cfg`` the merged settings
    (:func:`merge_config`), ``rng`` the run's ``numpy.random.Generator``.  The scene then
    appears in ``lbdem pack --scene`` and :func:`run_scene` by itself.
    """
    if not (isinstance(name, str) and name.isidentifier()):
        raise ParameterError(f"scene name must be an identifier, got {name!r}")
    SCENES[name] = factory


def scene_names():
    """Names of the registered scenes, in registration order (``lbdem pack --scene`` choices)."""
    return list(SCENES)


# ---------------------------------------------------------------------------
# geometry
# ---------------------------------------------------------------------------


def build_container(cfg, source):
    """The container of the ``container`` settings and the bed height it expects.

    Returns
    -------
    container : lbdem.dem.walls.Container
        Open-top box, periodic box or cylinder; its nominal top (:attr:`Container.top`)
        leaves room for the insertion sites.
    bed_height_estimate : float
        Loose-bed height (solid fraction 0.5), m; the periodic box's height.
    """
    c = cfg["container"]
    d = source.mean_diameter()
    V = float(np.sum(source.volumes() * source.counts))
    kind = c["kind"]
    if kind == "cylinder":
        D = float(c["diameter"])
        if not D > 0:
            raise ParameterError(f"container.diameter must be positive (m), got {D}")
        R = 0.5 * D
        area = math.pi * R * R
        lo, hi = [0.0, 0.0, 0.0], [D, D, None]
        out = {"kind": "cylinder", "centre": [R, R], "radius": R, "periodic": [False] * 3, "floor": True}
    elif kind in ("box", "periodic"):
        size = c["size"]
        if size is None:
            size = [6.0 * d, 6.0 * d] + ([6.0 * d] if kind == "periodic" else [])
        size = [float(s) for s in size]
        if any(not s > 0 for s in size):
            raise ParameterError(f"container.size must be positive (m), got {size}")
        area = size[0] * size[1]
        lo, hi = [0.0, 0.0, 0.0], [size[0], size[1], None]
        if kind == "periodic":
            if len(size) != 3:
                raise ParameterError("container.size of a periodic box needs three sides [lx, ly, lz] (m)")
            hi[2] = size[2]
            out = {"kind": "periodic", "periodic": [True] * 3, "floor": False}
        else:
            pl = bool(c["periodic_lateral"])
            out = {"kind": "box", "periodic": [pl, pl, False], "floor": True}
    else:
        raise ParameterError(f"container.kind must be box, periodic or cylinder, got {kind!r}")
    bed_height = V / (0.5 * area)  # m, loose bed (solid fraction 0.5)
    if kind == "periodic":
        bed_height = hi[2]
    if hi[2] is None:
        if c["height"] is not None:
            hi[2] = float(c["height"])
        else:
            # loose bed estimate (solid fraction 0.5) + insertion space: as many layers of
            # insertion sites (counted with the inserter's own lattice) as the rain or a group needs
            from .insertion import lattice_sites

            ins = cfg["insertion"]
            brad = float(source.bounding_radii().max())
            s = 2 * brad * (1 + ins["gap"]) + 2 * ins["jitter"] * brad
            H = V / (0.5 * area)
            probe = {**out, "lo": lo, "hi": [hi[0], hi[1], math.inf]}
            per_layer = len(lattice_sites(probe, brad, 0.0, 1, gap=ins["gap"], jitter=ins["jitter"],
                                          rng=np.random.default_rng(0)))
            if ins["mode"] == "rain":
                extra = (math.ceil(source.n_particles / per_layer) + 2) * s
            else:
                extra = (math.ceil(ins["group_size"] / per_layer) + 2) * s + H
            hi[2] = H + ins["drop_height"] * d + extra
    out["lo"] = lo
    out["hi"] = hi
    return Container.from_dict(out), bed_height  # cylinder: open top, nominal top hi[2]


def _material(cfg, density):
    from .bodies import Material

    m = cfg["material"]
    return Material(float(density), law=m["law"], youngs_modulus=m["youngs_modulus"], poisson=m["poisson"],
                    stiffness=m["stiffness"], restitution=m["restitution"], friction=m["friction"],
                    rolling_friction=m["rolling_friction"], wall_friction=m["wall_friction"])


# ---------------------------------------------------------------------------
# scene factories
# ---------------------------------------------------------------------------


def _inserter(source, cfg, container, rng):
    from .insertion import Inserter

    ins = cfg["insertion"]
    d = source.mean_diameter()
    sids = source.shape_ids()
    segp = segq = None
    if ins["mode"] == "as_segmented":
        segp, segq = source.segmented_positions, source.segmented_quaternions
        if segp is None or len(segp) != source.n_particles:
            raise ParameterError("insertion mode as_segmented needs one segmented position per grain "
                                 "(a grain library packed with each grain once, no --count)")
        if segq is None:
            segq = np.tile([1.0, 0.0, 0.0, 0.0], (len(segp), 1))
    else:
        sids = rng.permutation(sids)
    return Inserter(sids, source.bounding_radii(), container.to_dict(), mode=ins["mode"],
                    group_size=ins["group_size"],
                    drop_height=ins["drop_height"] * d, rest_speed=ins["rest_speed"] * math.sqrt(cfg["gravity"] * d),
                    max_interval=ins["max_interval"], gap=ins["gap"], jitter=ins["jitter"], rng=rng,
                    segmented_positions=segp, segmented_quaternions=segq, gravity=cfg["gravity"])


def _stop(cfg):
    s = cfg["stop"]
    for k in ("t_max", "check_interval"):
        if not s[k] > 0:
            raise ParameterError(f"stop.{k} must be positive (s), got {s[k]}")
    return StopCriterion(float(s["ke_rel"]), float(s["speed_rel"]), float(s["t_max"]),
                         float(s["check_interval"]), float(s["min_time"]), float(s["rest_window"]))


def vacuum(source, cfg, container, rng):
    """Grains settling under gravity, no fluid."""
    return Scene("vacuum", container, _inserter(source, cfg, container, rng), _stop(cfg))


def plug(source, cfg, container, rng):
    """Grains settling against a uniform upward Stokes plug flow.

    Drag, buoyancy and rotational drag of :class:`lbdem.dem.drag.PlugFlow`; no lattice.
    """
    from .drag import PlugFlow, VoidageGrid, check_fluidisation

    p = cfg["plug"]
    d_shape = source.diameters()
    v_shape = source.volumes()
    umf = check_fluidisation(0.0, p["fluid_density"], source.density, p["viscosity"], d_shape,
                             cfg["gravity"], warn=False)
    U = p["superficial_velocity"]
    if U is None:
        U = float(p["u_over_umf"]) * umf
    c = container.to_dict()  # hi[2]: the nominal top
    lo = np.asarray(c["lo"], float)
    hi = np.asarray(c["hi"], float)
    inside = None
    if c["kind"] == "cylinder":
        cx, cy = c["centre"]
        R = c["radius"]

        def inside(pts):
            return (pts[:, 0] - cx) ** 2 + (pts[:, 1] - cy) ** 2 <= R * R
    cell = float(p["voidage_cell"]) * source.mean_diameter()
    grid = VoidageGrid(lo, hi, cell, periodic=c["periodic"], inside=inside)
    holder = {}

    def diam(sim):
        return d_shape[holder["sids"][: len(sim.positions)]]

    def vol(sim):
        return v_shape[holder["sids"][: len(sim.positions)]]

    model = PlugFlow(U, p["fluid_density"], p["viscosity"], diameters=diam, volumes=vol,
                     particle_density=source.density, voidage=grid, closure=p["closure"],
                     gravity=cfg["gravity"])
    model._holder = holder
    return Scene("plug", container, _inserter(source, cfg, container, rng), _stop(cfg), forces=model,
                 info={"superficial_velocity": U, "u_mf": umf, "u_over_umf": U / umf})


register_scene("vacuum", vacuum)
register_scene("plug", plug)


def fluid(source, cfg, container, rng):
    """Grains settling in the LBM fluid (two-way coupled lattice Boltzmann; spheres and
    library grains): the forces object is :class:`lbdem.dem.fluid_scene.LatticeFluid`."""
    from .fluid_scene import LatticeFluid  # lazy: the coupling compiles only when used

    model = LatticeFluid(source, cfg, container)
    return Scene("fluid", container, _inserter(source, cfg, container, rng), _stop(cfg), forces=model,
                 needs_lattice=True, info=model.info)


register_scene("fluid", fluid)


# ---------------------------------------------------------------------------
# running a scene
# ---------------------------------------------------------------------------


def _stiffness_text(sim, cfg):
    return getattr(sim, "_stiffness_text", f"{cfg['material']['law']} contacts")


def _final_info(sc, sim):
    """The scene's ``info`` after its forces object (if it keeps running totals, e.g. the
    fluid scene's time split) has brought it up to date."""
    finish = getattr(sc.forces, "finish", None)
    if callable(finish):
        finish(sim)
    return sc.info


def run_scene(source, scene="vacuum", config=None, *, seed=None, progress=True, checkpoint=None,
              checkpoint_every=None, resume=False):
    """Run a scene and return the :class:`lbdem.packing.Packing`.

    Parameters
    ----------
    source : lbdem.packing.ParticleSource
    scene : str
        A registered scene (:func:`scene_names`: ``vacuum``, ``plug``).
    config : dict
        Settings over :data:`DEFAULTS` (see ``config/dem_default.yaml``).
    seed : int, optional
        Overrides ``config["seed"]``.
    progress : bool
        Report progress (:class:`lbdem.progress.Progress`).
    checkpoint, checkpoint_every, resume : path, s, bool
        Save the running state every ``checkpoint_every`` s of wall time and continue
        from it (:mod:`lbdem.dem.checkpoint`).

    Returns
    -------
    lbdem.packing.Packing
    """
    from ..progress import Progress
    from .simulation import Simulation

    cfg = merge_config(config)
    source = _shapes_in_use(source)
    if seed is not None:
        cfg["seed"] = int(seed)
    if scene not in SCENES:
        raise ParameterError(f"unknown scene {scene!r}; choose one of {', '.join(SCENES)}")
    rng = np.random.default_rng(cfg["seed"])
    container, bed_height = build_container(cfg, source)
    sc = SCENES[scene](source, cfg, container, rng)
    g = float(cfg["gravity"])
    sim = Simulation(source.shapes, _material(cfg, source.density), container,
                     gravity=(0.0, 0.0, -g), dt=cfg["dt"], bed_height=bed_height,
                     threads=None if cfg["threads"] == "auto" else cfg["threads"], progress=False)
    auto_threads = cfg["threads"] == "auto"
    if auto_threads:
        import numba

        all_threads = int(numba.config.NUMBA_NUM_THREADS)
        node_counts = np.diff(sim.shape_table.node_off)  # surface nodes per shape (0 for spheres)
    dt = float(sim.dt)
    vols = source.volumes()
    masses_shape = source.density * vols
    d_mean = source.mean_diameter()
    m_mean = float(np.average(masses_shape, weights=source.counts))
    ke_tol, v_tol = sc.stop.thresholds(m_mean, d_mean, g)
    holder = getattr(sc.forces, "_holder", None)
    ins = sc.inserter
    if holder is not None:
        holder["sids"] = ins.shape_ids
    forces = sc.forces
    if forces is not None:
        sim.external = forces
    from .sleep import Sleeper
    sleeper = Sleeper(cfg["sleep"], d_mean, g, bound=lambda s_: s_.shape_table.sbound[s_.shape_ids])
    chunk = max(1, int(round(sc.stop.check_interval / dt)))
    out_int = float(cfg["output"]["interval"] or 0.0)
    N = len(ins.shape_ids)
    frames = {"time": [], "count": [], "position": [], "quaternion": [], "velocity": [], "omega": []}

    def record():
        n = len(sim.positions)
        frames["time"].append(float(sim.time))
        frames["count"].append(n)
        for key, attr, w in (("position", "positions", 3), ("quaternion", "quaternions", 4),
                             ("velocity", "velocities", 3), ("omega", "omegas", 3)):
            a = np.full((N, w), np.nan)
            a[:n] = np.asarray(getattr(sim, attr))
            frames[key].append(a)

    prog = Progress(f"pack {sc.name}", total=None, enabled=progress)
    t_wall = _time.perf_counter()
    next_frame = 0.0
    reason = None
    rest_since = None
    rest_for = sc.stop.rest_window * math.sqrt(d_mean / g)
    n_sep = []
    steps = 0
    from . import checkpoint as _ck

    ck, (next_frame, rest_since, steps, n_sep) = _ck.start(
        checkpoint, checkpoint_every, resume, source, scene, cfg, sim, ins, rng, frames,
        (next_frame, rest_since, steps, n_sep), forces=forces, sleep=sleeper)
    from ..errors import InterruptedRun, deferred_signals

    try:
        while True:
            # SIGTERM is held to the end of an iteration: the state is then consistent and
            # (with checkpoints) saved on the way out, as at the top of the loop
            with deferred_signals():
                if ck is not None:
                    ck.maybe_save(sim, ins, rng, frames, (next_frame, rest_since, steps, n_sep))
                n_in = len(sim.positions)
                speeds = np.linalg.norm(np.asarray(sim.velocities), axis=1) if n_in else np.zeros(0)
                if ins.due(float(sim.time), speeds):
                    present = ins.shape_ids[:n_in]
                    sids, pos, quat = ins.next_group(float(sim.time), np.asarray(sim.positions).reshape(-1, 3), present)
                    sim.add(sids, pos, quaternions=quat)
                    if auto_threads:
                        # threads cost more than they save on small beds of spheres, but pay on level-set
                        # beds (300 sand grains x 500 nodes: 2 threads 1.40x faster on an idle 2-core
                        # machine; benchmarks/results/dem.md); Simulation still falls back to one
                        # thread while the machine is oversubscribed
                        n_now = len(sim.positions)
                        nodes_now = int(node_counts[ins.shape_ids[:n_now]].sum())
                        sim.threads = all_threads if (n_now >= 20000 or nodes_now >= AUTO_THREADS_NODES) else 1
                    if ins.mode == "as_segmented":
                        n_sep.append(_separate(sim, ins, masses_shape, g, cfg, d_mean))
                if out_int > 0 and sim.time >= next_frame - 1e-12:
                    record()
                    next_frame += out_int
                if forces is not None and hasattr(forces, "before_chunk"):
                    forces.before_chunk(sim)
                sim.step(chunk)
                steps += chunk
                t = float(sim.time)
                sleeper.update(sim, t, chunk)
                pos = np.asarray(sim.positions)
                vel = np.asarray(sim.velocities)
                ke = float(sim.kinetic_energy())
                if not (np.all(np.isfinite(pos)) and np.isfinite(ke)):
                    raise StabilityError(f"DEM state became non-finite at t = {t:.4g} s with dt = {dt:.3g} s "
                                         f"({_stiffness_text(sim, cfg)}): lower dt or the stiffness")
                vmax = float(np.max(np.linalg.norm(vel, axis=1))) if len(vel) else 0.0
                prog.update(steps, grains=len(pos), t_s=t, ke_per_grain=ke / max(len(pos), 1), vmax=vmax)
                if ins.done and t >= sc.stop.min_time and ke / max(len(pos), 1) < ke_tol and vmax < v_tol:
                    if sleeper.wake_all(sim, t):  # the rest test of the whole bed, every grain awake
                        rest_since = None
                        continue
                    if rest_since is None:
                        rest_since = t
                    if t - rest_since >= rest_for - 1e-12:
                        reason = "at rest"
                        break
                else:
                    rest_since = None
                if t >= sc.stop.t_max:
                    reason = "time limit"
                    break
    except InterruptedRun:  # SIGTERM / Ctrl-C, held to the end of an iteration: keep the state
        if ck is not None:
            ck.save_now(sim, ins, rng, frames, (next_frame, rest_since, steps, n_sep))
        raise
    wall = _time.perf_counter() - t_wall
    if out_int > 0:
        record()
    prog.close(f"{reason} at t = {float(sim.time):.4g} s after {steps} steps, {wall:.1f} s wall")
    n = len(sim.positions)
    stats = dict(sim.stats) if isinstance(getattr(sim, "stats", None), dict) else {}
    settings = {
        "scene": sc.name,
        "source": source.description,
        "config": cfg,
        "seed": cfg["seed"],
        "container": {**container.to_dict(), "bed_height_estimate": bed_height},
        "dt": dt,
        "steps": steps,
        "stop_reason": reason,
        "stop_thresholds": {"ke_per_grain_J": ke_tol, "max_speed_m_s": v_tol},
        "final_max_overlap_m": float(sim.max_overlap()),
        "final_contacts": int(getattr(sim, "contact_count", 0)),
        "pair_list_size": int(len(getattr(sim, "_pj", ()))),
        "threads": cfg["threads"],
        "threads_used": sim.threads,  # what `auto` chose at the last insertion (None: numba's setting)
        "final_max_overlap_over_d": float(sim.max_overlap()) / d_mean,
        "wall_time_run_s": wall,
        "particle_steps": int(steps * n),
        "groups": ins.n_groups,
        "engine_stats": stats,
        "stiffness_N_m": float(getattr(sim, "stiffness", float("nan"))),
        "youngs_modulus_Pa": getattr(sim, "youngs_modulus", None),
        "contact_duration_s": float(getattr(sim, "contact_duration", float("nan"))),
        "contact_duration_central_s": float(getattr(sim, "contact_duration_central", float("nan"))),
        "stiffness_text": _stiffness_text(sim, cfg),
        "sleep": sleeper.info(sim),
        **(_final_info(sc, sim)),
    }
    if n_sep:
        settings["separation"] = n_sep
    if forces is not None and getattr(forces, "u_mf", None) is not None:
        settings["u_mf"] = forces.u_mf
    for k in list(frames):
        frames[k] = np.asarray(frames[k]) if frames[k] else np.zeros((0,))
    frames["interval"] = out_int
    return Packing(shapes=source.shapes, shape_id=ins.shape_ids[:n], position=np.asarray(sim.positions),
                   quaternion=np.asarray(sim.quaternions), velocity=np.asarray(sim.velocities),
                   omega=np.asarray(sim.omegas), container=container, time=float(sim.time),
                   density=source.density, frames=frames, settings=settings)


def _shapes_in_use(source):
    """The source without its shapes drawn 0 times (their ids renumbered in order).

    A shape with no grain in the bed must not set the engine's time step, skin or cell
    size: ``lbdem pack --count`` on a sand-300 library draws whole grains only, and its
    377 border-cut slivers (counts 0, the lightest 5e-11 kg) made dt 0.35 us instead of
    the 1.7 us of the grains packed (benchmarks/results/seed_cases.md, packing).
    """
    import dataclasses

    counts = np.asarray(source.counts)
    if counts.size == 0 or np.all(counts > 0):
        return source
    keep = np.flatnonzero(counts > 0)
    grains = source.grains
    return dataclasses.replace(source, shapes=[source.shapes[i] for i in keep], counts=counts[keep],
                               grains=None if grains is None else [grains[i] for i in keep])


def _separate(sim, ins, masses_shape, g, cfg, d_mean):
    """Separate overlapping segmented grains with gravity cancelled by an external force."""
    from .insertion import separate_overlaps

    def gravity_off(s):
        old = s.external

        def cancel(sm):
            n = len(sm.positions)
            F = np.zeros((n, 3))
            F[:, 2] = masses_shape[ins.shape_ids[:n]] * g
            return F, np.zeros((n, 3))
        s.external = cancel

        def restore():
            s.external = old
        return restore

    return separate_overlaps(sim, tol=cfg["insertion"]["separate_tol"] * d_mean, gravity_off=gravity_off)

"""The ``fluid`` packing scene: grains settling in the lattice Boltzmann fluid (issue 10).

``lbdem pack SOURCE --scene fluid`` runs the packing scene of :mod:`lbdem.dem.scenes`
(same sources, containers, insertion in groups, stop criterion and ``packing.h5``)
with the grains two-way coupled to a D3Q19 fluid.  The fluid is
:class:`lbdem.coupling.engine.CoupledSimulation` (its lattice, moving bounce-back,
momentum-exchange force, refill; no second coupling code): the packing's DEM
:class:`~lbdem.dem.Simulation` integrates the grains, and :class:`LatticeFluid`, its
external-force hook, advances the fluid one LB step every ``n_sub`` DEM steps with the
grains held as *prescribed* particles at the DEM's state (position, velocity,
orientation, angular velocity), returning the hydrodynamic force and torque of the last
LB step (averaged over two LB steps, the engine's default; the force of the boundary pass
at the end of that step, ``force_timing: next``) plus the buoyancy
``rho_f V g`` (the lattice has no hydrostatic pressure).  When a group is inserted the
engine is rebuilt for the new number of grains and the fluid state carried over.

Settings (``fluid:`` section of the packing config, SI)::

    fluid:
      density: 1000.0            # kg/m^3
      viscosity: 1.0e-3          # Pa s (dynamic)
      voxels_per_diameter: 10.0  # lattice spacing = mean equivalent diameter / this
      tau: null                  # null: lattice Mach 0.05 at the grains' largest speed (<= 1, >= 0.515)
      precision: float64         # float64 | float32
      map_tolerance: 0.01        # voxels: a grain that moved less is left where it was mapped
      threads: auto              # numba threads of the LB steps (auto: all; one when oversubscribed)

Threads: the LB step is called from inside a DEM step, whose own ``threads: auto`` keeps
numba at one thread on beds under 50000 level-set nodes; each LB step therefore sets its
own count (``fluid.threads``) and restores the DEM's after it; the trajectory is bitwise
the same at 1 and 2 LB threads (tests/test_fluid_scene.py; also a 20-grain sand pour).  The 320-grain sand pack of
benchmarks/seed_packing.yaml: 3076 s alone on 2 cores (benchmarks/results/seed_cases.md).

Map tolerance: the engine re-maps a grain (its solid nodes, level set on its bounding
box) and rebuilds its links every LB step; most grains of a pack rest in the bed.  A
grain whose pose the engine would map this step (the DEM's state moved on by its velocity
over the LB step) lies within ``map_tolerance`` voxels of the pose it mapped last -- the
largest displacement of a point of the grain, bounded by the centre's displacement plus
the rotation angle times the grain's bounding radius -- is handed over at that last pose
(``engine.hold``; its velocity and angular velocity are the current ones, so its wall
velocity acts), and the engine's exact skip leaves its nodes untouched
(:func:`lbdem.coupling.mapping.map_particles_skip`).  The solid nodes then lag the DEM by
at most ``map_tolerance`` voxels (a centre-inside test changes a node only when the
surface crosses its centre); 0 hands every grain's DEM pose over every LB step (as
before).  Measured (issue 10): ten 2 mm spheres poured to rest (tests/test_fluid_scene_lattice.py's
settings, 2803 LB steps): 76 % of the grain-steps held, the final heights within 7e-8 d and the
positions within 7e-4 d of map_tolerance 0 (tests/test_coupling_map_skip.py: nine resting
spheres, 99 % held, heights within 1e-4 d, forces within 2 % of their buoyant weight); ten
sand grains of the seed study (benchmarks/seed_packing.yaml, 12 voxels per d) relaxing in the
fluid from a vacuum pack (251 LB steps, moving up to 0.17 d): 62 % held, positions within
4.2e-5 d of map_tolerance 0, mapping 49.8 -> 24.4 ms per LB step (load 15 on 2 cores);
windows of 40 LB steps alternating 0 / 0.01 later in the same run (79 % held): median mapping
57.4 -> 11.7 ms per LB step, boundary unchanged (the links are still rebuilt every step).

Sleeping grains (``sleep.depth``, :mod:`lbdem.dem.sleep`): a grain the DEM holds fixed deep
in the bed is at rest where the engine last mapped it.  At the next rebuild (a group
insertion, the lattice growing) its solid nodes -- the old engine's mapping -- become static
nodes of the new engine's stream table (``CoupledSimulation(static=...)``: half-way bounce-back,
as the nodes outside a cylinder container) and it leaves the engine's particles: no links, no
mapping, no force (the DEM does not move it).  Half-way bounce-back on a node at rest is what
the moving links give a particle at rest, so the fluid is unchanged: the awake grains' forces
and paths are bit for bit those with the sleepers kept as particles at rest
(tests/test_fluid_scene_sleep.py).  When the DEM wakes the bed for the final rest test the next
LB step rebuilds the engine with every grain a particle again.  Checkpoints keep the static
grains and their nodes.

Resolution: ``voxels_per_diameter`` counts voxels across the number-mean volume-equivalent
diameter of the grains in the bed (the shapes drawn at least once; issue 10: "at least 10
voxels per equivalent diameter").  The mean, not the smallest grain: the drag and the bed's
pore scale are set by the typical grain, and on a polydisperse library the smallest grain
would set the cost of the whole lattice (the seed comparison's sand: d_min / d_mean = 0.55,
so 12 voxels on the smallest grain were 22 per mean diameter, 6.3x the nodes).  The scene
warns (one line) when the smallest grain gets fewer than :data:`MIN_VOXELS_SMALLEST` voxels.

The lattice covers the container laterally (its size exactly: a whole number of voxels,
else an error naming ``container.size``) and vertically only the height the grains can
reach: from the floor to the highest grain top (bounding sphere, the new group's insertion
layer included) plus :data:`HEIGHT_MARGIN` largest bounding diameters, never above the
container's nominal top.  Its height is set again at every rebuild (each group insertion):
it grows with the bed and the insertion column, and it drops the fluid above that height
when a tall column (a group holding the largest grain) has settled; the fluid below is
carried over node by node (the node numbering is z-major, so a node keeps its index), in
the same AA parity, the new nodes at rest.  Between rebuilds, when a grain's top comes
within half the margin of the lattice top (a bounce, a lift by the fluid), the lattice
grows at that LB step the same way; a grain rising above the container's nominal top stops
the run with one line.  Walls on the container's wall faces and a wall on top of the
lattice, periodic where the container is.  The LB step is a whole number of DEM
steps: ``n_sub = floor(dt_LB / dt_DEM)`` with dt_LB from tau, then tau is set so that
``dt_LB = n_sub dt_DEM`` exactly.  The automatic tau (``tau: null``) aims at lattice Mach
0.05 at the largest speed a grain can reach (its terminal speed, or free fall from the top
of the lattice if smaller) and is raised to :data:`TAU_STABLE` (the smallest whole number of
DEM steps above it) when it falls below; if that costs more than lattice Mach
:data:`MACH_MAX` at that speed, the scene stops with one line naming the voxels per
diameter that would do (1 mm glass in water at 10 voxels per d: tau 0.506, refused; 16).

Shapes: spheres (analytic) and grains of a ``library.h5`` (the engine's trilinear
level set of the same library record, re-read at each rebuild).  Limits (stated, not
hidden): a cylinder container is a static staircase wall of the engine's lattice (its
bounding box, the nodes outside the cylinder solid: half-way bounce-back); no
lubrication correction (the DEM contact acts; the engine's lubrication works on its own
free particles).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time as _time

import numba
import numpy as np

from ..errors import InputError, ParameterError

#: defaults of the ``fluid:`` section (mirrored in config/dem_default.yaml)
FLUID_DEFAULTS = {
    "density": 1000.0,
    "viscosity": 1.0e-3,
    "voxels_per_diameter": 10.0,
    "tau": None,
    "precision": "float64",
    "map_tolerance": 0.01,
    "threads": "auto",
}
#: lattice Mach number at the expected grain speed when tau is not given
MACH_TARGET = 0.05
#: smallest automatic tau of the scene.  Measured (issue 10; 10 spheres of 1 mm glass in
#: water, 10 voxels per d, 4 d x 4 d periodic box): at tau 0.506 and 0.512 the grains
#: resting in contact on the floor grew a coupled fluid-grain oscillation (the fluid's
#: energy rose ~e-fold per 500 LB steps with the grains at rest; frozen grains or grains
#: whose velocity the fluid does not see decay instead) until the Mach guard stopped the
#: run; at tau 0.518 the same pour comes to rest.  The engine's force then came one LB step
#: late; with ``force_timing: next`` (the force for the velocity just given) the resting
#: grains' fluid energy (with its acoustic part) decays over 3000 LB steps at every tau from
#: 0.505 to 0.52 (-0.5 to -1.8 per 1000 steps; 0.503: +0.6; before: +2.1 at 0.505, +1.6 at
#: 0.506; tests/test_fluid_scene_rest.py), but the whole water pour at the automatic tau 0.506
#: still stops on the DEM's energy guard, at t = 0.15 s instead of 0.07 s: the floor stays
TAU_STABLE = 0.515
#: largest lattice Mach number at the expected grain speed that the automatic tau accepts
#: when it raises tau to TAU_STABLE (the fluid Mach guard is 0.15)
MACH_MAX = 0.1
#: margin of the lattice above the highest grain top, in largest bounding diameters of the
#: grains in the bed (a new group is released at rest this far below the lid; the lattice
#: grows between rebuilds when a grain's top comes within half of it)
HEIGHT_MARGIN = 2.0
#: the scene warns when the smallest grain is resolved by fewer voxels than this
MIN_VOXELS_SMALLEST = 6.0


class LatticeFluid:
    """External-force model of the packing DEM: the grains in the LB fluid.

    Parameters
    ----------
    source : lbdem.packing.ParticleSource
    cfg : dict
        Merged packing settings (``cfg["fluid"]``, ``cfg["gravity"]``).
    container : lbdem.dem.walls.Container

    Attributes
    ----------
    dx, dt_lb, tau, n_sub : float, float, float, int
        Lattice spacing (m), LB step (s), relaxation time, DEM steps per LB step
        (dt_lb, tau, n_sub fixed at the first call, when the DEM step is known).
    shape : (nx, ny, nz)
        The lattice in use (its height follows the bed, :meth:`_height_nodes`).
    nz_max, margin : int, float
        The tallest lattice (the container's nominal top), nodes; the margin above the
        highest grain top, m (:data:`HEIGHT_MARGIN` largest bounding diameters).
    info : dict
        Settings and cost (``packing.h5`` settings): time split into fluid (LB sweep,
        mapping, refill, links), coupling (state exchange, rebuilds) and DEM.
    """

    #: sleeping grains (lbdem.dem.sleep) become static walls of the lattice at the next rebuild
    #: (False: they stay prescribed particles at rest; the fluid is the same, at more cost)
    static_sleepers = True

    def __init__(self, source, cfg, container):
        f = cfg["fluid"]
        self.rho_f = float(f["density"])
        self.mu = float(f["viscosity"])
        vpd = float(f["voxels_per_diameter"])
        for k, v in (("density", self.rho_f), ("viscosity", self.mu), ("voxels_per_diameter", vpd)):
            if not v > 0:
                raise ParameterError(f"fluid.{k} must be positive, got {v}")
        if f["tau"] is not None and not float(f["tau"]) > 0.5:
            raise ParameterError(f"fluid.tau must be above 0.5, got {f['tau']}")
        if f["precision"] not in ("float64", "float32"):
            raise ParameterError(f"fluid.precision must be float64 or float32, got {f['precision']!r}")
        self.cfg = cfg
        self.g = float(cfg["gravity"])
        from .bodies import SphereShape

        # spheres map analytically; library grains by the engine's level set of the same
        # library record (the shape remembers its library file and grain id)
        self.library = [None if isinstance(sh, SphereShape) else
                        (getattr(sh, "library", None), getattr(sh, "grain_id", -1)) for sh in source.shapes]
        for k, lib in enumerate(self.library):
            if lib is not None and (not lib[0] or lib[1] is None or int(lib[1]) < 0):
                raise ParameterError(f"scene fluid: grain shape {k} is neither a sphere nor a grain of a "
                                     "library.h5 (its level set cannot be mapped); use a library or sphere source")
        c = container.to_dict()
        # a cylinder: the lattice is its bounding box (2 R x 2 R, walls), the nodes outside
        # the cylinder a static wall of the engine (domain.cylinder)
        self.cylinder_radius = float(c["radius"]) if c["kind"] == "cylinder" else None
        self.volume = np.asarray(source.volumes(), float)
        self.radius = 0.5 * (6.0 * self.volume / math.pi) ** (1.0 / 3.0)  # volume-equivalent
        self.rho_p = float(source.density)
        d_min = float(2.0 * self.radius.min())
        # the resolution counts voxels across the mean equivalent diameter of the grains in the
        # bed (module docstring); the smallest grain's count is reported and warned about
        self.d_ref = d_ref = float(source.mean_diameter())
        lo = np.asarray(c["lo"], float)
        hi = np.asarray(c["hi"], float)
        self.lo = lo
        L = hi - lo
        nx = max(1, math.ceil(L[0] / (d_ref / vpd) - 1e-9))
        dx = L[0] / nx
        if d_min / dx < MIN_VOXELS_SMALLEST:
            import warnings

            warnings.warn(f"scene fluid: the smallest grain (equivalent diameter {d_min:.3g} m) is "
                          f"{d_min / dx:.1f} voxels across at fluid.voxels_per_diameter = {vpd:g} of the mean "
                          f"diameter {d_ref:.3g} m (fewer than {MIN_VOXELS_SMALLEST:g}: its drag is coarse); "
                          "raise fluid.voxels_per_diameter", stacklevel=2)
        ny = int(round(L[1] / dx))
        if abs(ny * dx - L[1]) > 1e-6 * L[1]:
            raise ParameterError(f"scene fluid: container.size {L[0]:.6g} x {L[1]:.6g} m is not a whole number "
                                 f"of voxels of {dx:.4g} m on both sides; use equal sides or sides in a ratio "
                                 f"of whole numbers")
        nz = max(1, math.ceil(L[2] / dx - 1e-9))
        self.dx = dx
        #: the tallest lattice: the container's nominal top; the lattice in use is shorter
        #: (:meth:`_height_nodes`), set at each rebuild
        self.nz_max = nz
        self.brad = np.asarray(source.bounding_radii(), float)
        self.margin = HEIGHT_MARGIN * 2.0 * float(self.brad.max())
        self.shape = (nx, ny, nz)
        self.periodic = [bool(v) for v in c["periodic"]]
        self.box = np.array([nx * dx, ny * dx, nz * dx])
        self.tau_cfg = None if f["tau"] is None else float(f["tau"])
        self.precision = f["precision"]
        #: voxels a grain may move from the pose the engine last mapped before it is re-mapped
        self.map_tolerance = float(f.get("map_tolerance", FLUID_DEFAULTS["map_tolerance"]))
        if not self.map_tolerance >= 0.0:
            raise ParameterError(f"fluid.map_tolerance must be >= 0 (voxels), got {f.get('map_tolerance')}")
        self.held_steps = 0  # grains x LB steps handed over at their last mapped pose
        thr = f.get("threads", FLUID_DEFAULTS["threads"])
        if thr is None or str(thr).lower() == "auto":
            self.threads = None
        elif isinstance(thr, (int, np.integer)) and not isinstance(thr, bool) and thr >= 1:
            self.threads = int(thr)
        else:
            raise ParameterError(f"fluid.threads must be 'auto' or a whole number >= 1, got {thr!r}")
        #: DEM indices of the engine's particles (the grains not static), in engine order
        self.eidx = np.zeros(0, np.int64)
        #: sleeping grains made static walls of the lattice at a rebuild: DEM index -> their
        #: solid nodes (flat z-major indices, the same in every lattice height)
        self.static_nodes = {}
        self.static_steps = 0  # grains x LB steps as static walls
        self.nu = self.mu / self.rho_f
        from ..coupling.engine import TAU_MAX, terminal_velocity

        # the fastest a grain can fall: released from rest, it approaches its terminal speed
        # from below and cannot outrun free fall (buoyancy-reduced gravity) from the top of
        # the lattice either (free fall can only be the smaller in a short container)
        u_t = max(terminal_velocity(2 * r, self.rho_p, self.rho_f, self.mu, self.g) for r in np.unique(self.radius))
        g_red = abs(self.g) * max(0.0, 1.0 - self.rho_f / self.rho_p)
        u_ff = math.sqrt(2.0 * g_red * nz * dx)
        self.u_expected = min(u_t, u_ff)
        self._dt_stable = (TAU_STABLE - 0.5) / 3.0 * dx * dx / self.nu
        if self.tau_cfg is not None:
            self.dt_target = (self.tau_cfg - 0.5) / 3.0 * dx * dx / self.nu
        else:
            dt_mach = MACH_TARGET / math.sqrt(3.0) * dx / max(self.u_expected, 1e-30)
            self.dt_target = min(dt_mach, (TAU_MAX - 0.5) / 3.0 * dx * dx / self.nu)
        self.n_sub = None
        self.dt_lb = None
        self.tau = None
        self.engine = None
        self.n = 0
        self._sub = 0
        self._F_out = None  # the force (buoyancy included) returned on the DEM steps between LB steps
        self.F = np.zeros((0, 3))
        self.T = np.zeros((0, 3))
        self._holder = {}
        self.t_coupling = 0.0
        self.t_fluid_phases = {}
        self.lb_steps = 0
        self.lb_threads_max = 0  # the most numba threads an LB step was given (fluid.threads)
        self._auto_threads = None  # fluid.threads auto: the count chosen at the last load check
        self.rebuilds = 0
        self.grows = 0  # rebuilds between group insertions (a grain near the lattice top)
        self.node_steps = 0  # lattice nodes x LB steps (the sweep's work)
        self.nodes_max = 0
        self.info = {"fluid": {"density": self.rho_f, "viscosity": self.mu, "voxel_size": dx,
                               "lattice": [nx, ny, nz], "lattice_max": [nx, ny, 0],
                               "lattice_container": [nx, ny, nz], "height_margin_m": self.margin,
                               "voxels_per_diameter": d_ref / dx, "voxels_per_smallest_diameter": d_min / dx,
                               "expected_speed_m_s": self.u_expected}}

    # ------------------------------------------------------------------
    def _fix_time_step(self, dt_dem):
        self.n_sub = max(1, int(math.floor(self.dt_target / dt_dem + 1e-9)))
        if self.tau_cfg is None and self.n_sub * dt_dem < self._dt_stable:
            # below the scene's stable tau: the smallest whole number of DEM steps above it,
            # if the lattice Mach at the expected speed stays acceptable
            n = max(1, int(math.ceil(self._dt_stable / dt_dem - 1e-9)))
            ma = math.sqrt(3.0) * self.u_expected * n * dt_dem / self.dx
            if ma > MACH_MAX:
                # finer voxels raise tau at a given Mach (tau - 1/2 = sqrt(3) nu Ma / (u dx)): the
                # fewest voxels per diameter that pass, the LB step a whole number of DEM steps
                vpd = None
                for v in range(int(self.d_ref / self.dx) + 1, 129):
                    h = self.d_ref / v
                    k = max(1, int(math.ceil((TAU_STABLE - 0.5) / 3.0 * h * h / self.nu / dt_dem - 1e-9)))
                    if math.sqrt(3.0) * self.u_expected * k * dt_dem / h <= MACH_MAX:
                        vpd = v
                        break
                tau_m = 0.5 + 3.0 * self.nu * self.n_sub * dt_dem / (self.dx * self.dx)
                raise ParameterError(
                    f"scene fluid: tau = {tau_m:.4f} (lattice Mach {MACH_TARGET} at the grains' expected speed "
                    f"{self.u_expected:.3g} m/s, voxel {self.dx:.3g} m) is below the scene's stable "
                    f"{TAU_STABLE} (grains at rest in contact excite a growing fluid mode), and tau "
                    f"{0.5 + 3.0 * self.nu * n * dt_dem / self.dx ** 2:.4f} gives lattice Mach {ma:.3f} > {MACH_MAX}; "
                    + (f"use fluid.voxels_per_diameter >= {vpd}, " if vpd else "use ")
                    + "a more viscous fluid, or set fluid.tau")
            self.n_sub = n
        self.dt_lb = self.n_sub * dt_dem
        self.tau = 0.5 + 3.0 * self.nu * self.dt_lb / (self.dx * self.dx)
        if self.tau < 0.505:
            raise ParameterError(
                f"scene fluid: tau = {self.tau:.4f} (LB step {self.dt_lb:.3g} s = {self.n_sub} DEM steps of "
                f"{dt_dem:.3g} s at voxel {self.dx:.3g} m) is below 0.505; raise fluid.viscosity, lower "
                "fluid.voxels_per_diameter or set a larger dt")
        u_lu = self.u_expected * self.dt_lb / self.dx
        self.info["fluid"].update({"tau": self.tau, "dt_lb": self.dt_lb, "dem_substeps": self.n_sub,
                                   "expected_speed_lattice": u_lu})

    def _case(self, sim, old=None):
        from ..coupling.case import ParticleSpec, case_from_dict

        # a validated case with one particle (domain, fluid, numerics), then the grains
        # as prescribed particles at the DEM's state: grains in contact overlap slightly,
        # which the case file checks would refuse.  The one particle is a sphere of the
        # mean grain diameter (the one the resolution is set by; a dummy of 2 voxels warned
        # "2 voxels across" on every fluid pack; the scene warns about the smallest grain)
        bnd = ["periodic" if p else "wall" for p in self.periodic]
        base = case_from_dict({
            "domain": {"size": [float(v) for v in self.box], "voxel_size": self.dx, "boundary": bnd,
                       **({} if self.cylinder_radius is None else {"cylinder": {"radius": self.cylinder_radius}})},
            "fluid": {"density": self.rho_f, "viscosity": self.mu, "tau": self.tau, "precision": self.precision},
            "gravity": [0.0, 0.0, -self.g],
            "particles": [{"shape": "sphere", "diameter": self.d_ref, "density": self.rho_p,
                           "position": [float(v) for v in 0.5 * self.box], "motion": "prescribed"}],
            "time": {"duration": 10.0 * self.dt_lb, "output_interval": self.dt_lb},
            "numerics": {"lubrication": False, "force_timing": "next"}}, source="scene fluid")
        e = self.eidx
        sids = self._holder["sids"][: sim.n][e]
        X = self._positions(sim)
        Q = np.array(sim.quaternions, float)
        if old is not None and old.P:
            # a rebuild: the grains the old engine held where it mapped them at its last LB
            # step, so that the new engine's solid nodes are the old ones (the carried
            # populations then keep their meaning) and the next LB step moves the grains to
            # the DEM's state with the engine's cover / refill accounting; a new group at its
            # insertion sites (the fluid there is covered)
            X[self._old_eidx] = old.X
            Q[self._old_eidx] = old.Q
        X, Q = X[e], Q[e]
        V = np.asarray(sim.velocities, float)[e]
        Om = np.asarray(sim.omegas, float)[e]
        specs = []
        for i, s in enumerate(sids):
            lib = self.library[s]
            specs.append(ParticleSpec(
                shape="sphere" if lib is None else "library", diameter=float(2.0 * self.radius[s]), length=None,
                density=self.rho_p, position=tuple(map(float, X[i])),
                quaternion=tuple(map(float, Q[i])), velocity=tuple(map(float, V[i])),
                angular_velocity=tuple(map(float, Om[i])), motion="prescribed",
                library_file=None if lib is None else str(lib[0]), grain=None if lib is None else int(lib[1])))
        specs = tuple(specs)
        return dataclasses.replace(base, particles=specs)

    def _positions(self, sim):
        X = np.asarray(sim.positions, float) - self.lo[None, :]
        for a in range(3):
            if self.periodic[a]:
                X[:, a] = np.mod(X[:, a], self.box[a])
        return X

    def _grain_top(self, sim):
        """Highest grain top (centre + bounding radius) above the floor, m (0 without grains)."""
        if sim.n == 0:
            return 0.0
        sids = self._holder["sids"][: sim.n]
        z = np.asarray(sim.positions, float)[:, 2] - self.lo[2]
        return float(np.max(z + self.brad[sids]))

    def _height_nodes(self, sim):
        """Lattice height (nodes) for the grains now: their highest top plus the margin,
        whole voxels, at most the container's nominal top (all of a periodic box)."""
        if self.periodic[2]:
            return self.nz_max
        nz = math.ceil((self._grain_top(sim) + self.margin) / self.dx - 1e-9)
        return int(min(self.nz_max, max(1, nz)))

    def _update_static(self, sim, old):
        """Static grains for the next engine: those still asleep stay static; the grains asleep
        now that the old engine mapped become static with its solid nodes (their pose is the
        one it mapped: a sleeping grain does not move); a woken grain is a particle again."""
        asleep = np.asarray(sim.asleep, bool)
        self.static_nodes = {i: v for i, v in self.static_nodes.items() if i < sim.n and asleep[i]}
        if old is None or not old.P or not asleep.any() or not self.static_sleepers:
            return
        new = [k for k, i in enumerate(self._old_eidx) if asleep[i]]
        if not new:
            return
        # their links bounce back as at rest from now on, as the moving links of a particle at
        # rest would at the new engine's first boundary pass (the old pass used their last
        # small velocity): redo the old engine's pass with them at rest before the carry
        old.V[new] = 0.0
        old.Om[new] = 0.0
        old._boundary()
        o = old.owner.reshape(-1)
        nodes = np.flatnonzero(o >= 0)
        own = o[nodes]
        order = np.argsort(own, kind="stable")
        nodes, own = nodes[order], own[order]
        ks = np.asarray(new, np.int64)
        lo = np.searchsorted(own, ks, "left")
        hi = np.searchsorted(own, ks, "right")
        for k, a, b in zip(ks, lo, hi):
            self.static_nodes[int(self._old_eidx[k])] = nodes[a:b].astype(np.int64)

    def _static_mask(self, nz):
        """(nz, ny, nx) bool of the static grains' nodes, None without any."""
        if not self.static_nodes:
            return None
        nx, ny, _ = self.shape
        m = np.zeros(nz * ny * nx, bool)
        allk = np.concatenate(list(self.static_nodes.values()))
        m[allk[allk < m.size]] = True
        return m.reshape(nz, ny, nx)

    def _rebuild(self, sim, nz=None, static=None):
        """A new engine for the grains in ``sim`` on a lattice ``nz`` nodes tall (default
        :meth:`_height_nodes`), the fluid state carried over node by node; the sleeping grains
        the old engine mapped become static walls (``static``: a checkpoint's static grains)."""
        from ..coupling.methods import simulation

        old = self.engine
        nx, ny, _ = self.shape
        nz = self._height_nodes(sim) if nz is None else int(nz)
        self.shape = (nx, ny, nz)
        self.box = np.array([nx * self.dx, ny * self.dx, nz * self.dx])
        self._old_eidx = self.eidx
        if static is None:
            self._update_static(sim, old)
        else:  # a checkpoint's static grains
            self.static_nodes = static
        st = np.fromiter(self.static_nodes, np.int64, len(self.static_nodes))
        self.eidx = np.setdiff1d(np.arange(sim.n, dtype=np.int64), st)
        eng = simulation(self._case(sim, old), progress=False, static=self._static_mask(nz))
        if old is not None:
            for k, v in old.phase_times.items():
                self.t_fluid_phases[k] = self.t_fluid_phases.get(k, 0.0) + v
            # carry the fluid over in the same AA parity (both layouts hold each node's 19
            # values in that node's own slots after a whole step); the node numbering is
            # z-major, n = (k ny + j) nx + i, so a node keeps its index in a taller or shorter
            # lattice of the same lateral size: the rows' first nx ny min(nz_old, nz) entries
            # carry over, the new nodes keep eng's rest state; the new grains' nodes are solid in eng
            eng.steps = old.steps
            eng.time = old.time
            keep = nx * ny * min(old.dims[0], nz)
            eng.f.reshape(19, eng.Ns)[:, :keep] = old.f.reshape(19, old.Ns)[:, :keep]
            # the two-step force average continues for the grains in both engines
            pos_new = np.full(sim.n, -1, np.int64)
            pos_new[self.eidx] = np.arange(len(self.eidx))
            k_new = pos_new[self._old_eidx]
            both = k_new >= 0
            eng.F_prev[k_new[both]] = old.F_prev[both]
            eng.T_prev[k_new[both]] = old.T_prev[both]
            eng._boundary()
        self.engine = eng
        self.n = sim.n
        self.rebuilds += 1
        self.nodes_max = max(self.nodes_max, int(eng.N))
        fi = self.info["fluid"]
        fi["lattice"] = [nx, ny, nz]
        fi["lattice_max"] = [nx, ny, max(nz, fi["lattice_max"][2])]
        self.F = np.zeros((self.n, 3))
        self.T = np.zeros((self.n, 3))
        self._F_out = None

    def _check_height(self, sim):
        """Grow the lattice now when a grain's top is within half the margin of its top
        (between rebuilds: a bounce, a lift by the fluid); a grain above the container's
        nominal top (the tallest lattice) stops the run."""
        if self.periodic[2]:
            return
        top = self._grain_top(sim)
        z_lid = self.shape[2] * self.dx
        if top <= z_lid - 0.5 * self.margin:
            return
        z_max = self.nz_max * self.dx
        if top > z_max:
            from ..errors import StabilityError

            raise StabilityError(
                f"scene fluid: a grain rose to z = {top + self.lo[2]:.4g} m (its top) above the tallest lattice, "
                f"the container's nominal top {z_max + self.lo[2]:.4g} m, at t = {float(sim.time):.4g} s; "
                "make the container taller (container.height) or lower insertion.drop_height")
        if self.shape[2] < self.nz_max:
            self._rebuild(sim)
            self.grows += 1

    def _held(self, X, Q, sim):
        """Grains whose pose the engine would map this step (the DEM's ``X``, ``Q`` moved on
        by the velocity over the LB step) is within ``map_tolerance`` voxels of the pose it
        mapped last (``engine.X``, ``engine.Q``): centre displacement (periodic: nearest
        image) plus rotation angle (bounded by the angle between ``Q`` and the mapped one
        plus ``|Omega| dt``) times the bounding radius."""
        eng = self.engine
        dt = eng.dt
        d = X + eng.V * dt - eng.X
        for a in range(3):
            if self.periodic[a]:
                d[:, a] -= self.box[a] * np.round(d[:, a] / self.box[a])
        q1 = eng.Q
        # conj(q1) q2: its vector part has the norm sin(angle / 2), its scalar part cos(angle / 2)
        rv = q1[:, :1] * Q[:, 1:] - Q[:, :1] * q1[:, 1:] - np.cross(q1[:, 1:], Q[:, 1:])
        rw = np.abs(np.sum(q1 * Q, axis=1))
        ang = 2.0 * np.arctan2(np.linalg.norm(rv, axis=1), rw) + np.linalg.norm(eng.Om, axis=1) * dt
        brad = self.brad[self._holder["sids"][: sim.n][self.eidx]]
        return np.linalg.norm(d, axis=1) + ang * brad <= self.map_tolerance * self.dx

    def _lb_threads(self):
        """Threads of the next LB step: ``fluid.threads``, or for ``auto`` all of numba's
        (NUMBA_NUM_THREADS) unless the machine is oversubscribed (load average above the
        cores + 0.5, checked every 256 LB steps: one thread, as the DEM does). The engine
        itself still runs a lattice of fewer than ``serial_below`` nodes on one thread."""
        top = int(numba.config.NUMBA_NUM_THREADS)
        if self.threads is not None:
            return max(1, min(self.threads, top))
        if self.lb_steps % 256 == 0 or self._auto_threads is None:  # the load changes slowly
            from .simulation import oversubscribed

            self._auto_threads = 1 if oversubscribed() else top
        return self._auto_threads

    def _lb_step(self, sim):
        eng = self.engine
        self.node_steps += int(eng.N)
        e = self.eidx
        self.static_steps += sim.n - len(e)
        X = self._positions(sim)[e]
        Q = np.asarray(sim.quaternions, float)[e]
        eng.V[:] = np.asarray(sim.velocities)[e]
        eng.Om[:] = np.asarray(sim.omegas)[e]
        if self.map_tolerance > 0.0 and eng.P:
            # resting grains stay where the engine mapped them (module docstring: map tolerance)
            hold = self._held(X, Q, sim)
            move = ~hold
            eng.X[move] = X[move]
            eng.Q[move] = Q[move]
            eng.hold[:] = hold
            self.held_steps += int(np.count_nonzero(hold))
        else:
            eng.X[:] = X
            eng.Q[:] = Q
            eng.hold[:] = False
        # the LB step runs on the fluid's threads, not the DEM's: it is called from inside the
        # DEM step, whose thread count (``threads: auto``: 1 on small beds) would otherwise hold
        old_threads = numba.get_num_threads()
        nt = self._lb_threads()
        self.lb_threads_max = max(self.lb_threads_max, nt)
        numba.set_num_threads(nt)
        try:
            eng.step(1)
        finally:
            numba.set_num_threads(old_threads)
        self.F = np.zeros((sim.n, 3))
        self.T = np.zeros((sim.n, 3))
        self.F[e] = eng.F_si  # a static grain is asleep: the DEM does not move it
        self.T[e] = eng.T_si
        self.lb_steps += 1

    def __call__(self, sim):
        n = sim.n
        if n and n == self.n and self._F_out is not None and self._sub % self.n_sub:
            # a DEM step between LB steps: the force of the last LB step, as returned then (the
            # DEM only reads it; its time counts as DEM time: ~2 us, against ~40 us before)
            self._sub += 1
            return self._F_out, self.T
        t0 = _time.perf_counter()
        if n == 0:
            return np.zeros((0, 3)), np.zeros((0, 3))
        if self.n_sub is None:
            self._fix_time_step(float(sim.dt))
        if n != self.n or (self.static_nodes and self._static_woken(sim)):
            self._rebuild(sim)
            self._sub = 0
        if self._sub % self.n_sub == 0:
            self._check_height(sim)
            t1 = _time.perf_counter()
            self._lb_step(sim)
            t0 += _time.perf_counter() - t1  # the LB step is fluid time (engine phases)
        self._sub += 1
        sids = self._holder["sids"][:n]
        F = self.F.copy()
        F[:, 2] += self.rho_f * self.volume[sids] * self.g  # buoyancy: no hydrostatic pressure in the lattice
        self._F_out = F
        self.t_coupling += _time.perf_counter() - t0
        self._update_info(sim)
        return F, self.T

    def _static_woken(self, sim):
        """True when a static grain has been woken (the final rest test): it must be a particle."""
        st = np.fromiter(self.static_nodes, np.int64, len(self.static_nodes))
        return bool(np.any(~np.asarray(sim.asleep, bool)[st]))

    # ------------------------------------------------------------------ checkpoints
    _COUNTERS = ("n", "_sub", "lb_steps", "rebuilds", "grows", "node_steps", "nodes_max", "static_steps",
                 "lb_threads_max")

    def save_state(self, g):
        """Write what the fluid needs to continue into the HDF5 group ``g`` (a packing
        checkpoint, :mod:`lbdem.dem.checkpoint`): the DEM substep counter, the forces
        being applied, and the coupled engine's state (populations, particle state, force
        history; :meth:`lbdem.coupling.engine.CoupledSimulation.state_dict`)."""
        for k in self._COUNTERS:
            g.attrs[k] = int(getattr(self, k))
        g.attrs["lattice_nz"] = int(self.shape[2])  # the lattice height in use (it follows the bed)
        # the time split so far (a resumed run's split then covers the whole pour)
        ph = dict(self.t_fluid_phases)
        if self.engine is not None:
            for k, v in self.engine.phase_times.items():
                ph[k] = ph.get(k, 0.0) + v
        g.attrs["time_fluid_phases"] = json.dumps(ph)
        g.attrs["time_coupling"] = float(self.t_coupling)
        g.attrs["lattice_nz_max"] = int(self.info["fluid"]["lattice_max"][2])
        g.create_dataset("F", data=np.asarray(self.F, float))
        g.create_dataset("T", data=np.asarray(self.T, float))
        # the static grains (sleeping grains made walls of the lattice) and their nodes
        ids = np.fromiter(self.static_nodes, np.int64, len(self.static_nodes))
        g.create_dataset("static_ids", data=ids)
        g.create_dataset("static_off", data=np.concatenate([[0], np.cumsum([len(self.static_nodes[int(i)])
                                                                            for i in ids])]).astype(np.int64))
        g.create_dataset("static_nodes", data=np.concatenate([self.static_nodes[int(i)] for i in ids])
                         if len(ids) else np.zeros(0, np.int64))
        if self.engine is None:
            return
        e = g.create_group("engine")
        for k, v in self.engine.state_dict().items():
            if isinstance(v, np.ndarray):
                e.create_dataset(k, data=v)
            elif k != "case_hash":  # the case is rebuilt from the grains on resume
                e.attrs[k] = v

    def load_state(self, g, sim):
        """Restore :meth:`save_state`'s state; ``sim`` holds the restored grains."""
        self._fix_time_step(float(sim.dt))  # n_sub, the LB step and tau: as in the saved run
        if "engine" in g:
            if int(g.attrs["n"]) != sim.n:
                raise InputError(f"{g.file.filename}: the fluid state is for {int(g.attrs['n'])} grains, the "
                                 f"checkpoint holds {sim.n}; delete it or run without --resume")
            # the saved lattice's height (a checkpoint from before the lattice followed the
            # bed: the container's nominal top)
            static = {}
            if "static_ids" in g:
                ids, off, nodes = g["static_ids"][()], g["static_off"][()], g["static_nodes"][()]
                static = {int(i): nodes[off[k]:off[k + 1]].astype(np.int64) for k, i in enumerate(ids)}
            self._rebuild(sim, nz=int(g.attrs.get("lattice_nz", self.nz_max)), static=static)
            self.info["fluid"]["lattice_max"][2] = int(g.attrs.get("lattice_nz_max", self.shape[2]))
            e = g["engine"]
            d = {k: e[k][()] for k in e}
            d.update({k: (v.item() if isinstance(v, np.generic) else v) for k, v in e.attrs.items()})
            self.engine.load_state_dict(d)
        for k in self._COUNTERS:
            if k in g.attrs:  # (grows, node_steps, nodes_max: not in older checkpoints)
                setattr(self, k, int(g.attrs[k]))
        if "time_fluid_phases" in g.attrs:
            # the engine rebuilt above starts its own phase clocks at zero
            self.t_fluid_phases = {k: float(v) for k, v in json.loads(g.attrs["time_fluid_phases"]).items()}
            if self.engine is not None:
                for k in self.engine.phase_times:
                    self.engine.phase_times[k] = 0.0
            self.t_coupling = float(g.attrs.get("time_coupling", 0.0))
        self.F = np.array(g["F"][()], float)
        self.T = np.array(g["T"][()], float)
        self._F_out = None

    def finish(self, sim):
        """Bring ``info`` up to date at the end of the run (it is refreshed only every
        200 LB steps while running; the final time split must count every step)."""
        self._update_info(sim, always=True)

    def _update_info(self, sim, always=False):
        if not always and self.lb_steps % 200 and self.lb_steps > 1:
            return
        ph = dict(self.t_fluid_phases)
        if self.engine is not None:
            for k, v in self.engine.phase_times.items():
                ph[k] = ph.get(k, 0.0) + v
        fluid = sum(ph.get(k, 0.0) for k in ("lb_sweep", "boundary", "mapping", "refill", "diagnostics"))
        self.info["fluid"].update({
            "lb_steps": self.lb_steps, "rebuilds": self.rebuilds, "grows": self.grows,
            "node_steps": self.node_steps, "lattice_nodes_max": self.nodes_max, "time_fluid_s": fluid,
            "map_tolerance": self.map_tolerance, "held_grain_steps": self.held_steps,
            "static_grain_steps": self.static_steps, "lb_threads_max": self.lb_threads_max,
            "time_fluid_phases_s": ph, "time_coupling_s": self.t_coupling,
            "time_dem_s": float(sim.stats.get("wall_seconds", 0.0)) - fluid - self.t_coupling,
            "mach_max": float(self.engine.mach_max) if self.engine is not None else 0.0})

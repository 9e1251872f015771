"""The coupled LBM-DEM time loop: :class:`CoupledSimulation`.

One LB step (as waLBerla's ``lbm_mesapd_coupling`` orders it):

1. **mapping** -- each particle's bounding box is re-voxelised (centre-inside test,
   :mod:`lbdem.coupling.mapping`); nodes a particle left are listed as uncovered; a
   particle whose lattice position and rotation are bitwise those of its last mapping,
   and of whose box no node was uncovered since, is skipped (the same owners bit for bit,
   :func:`lbdem.coupling.mapping.map_particles_skip`; ``map_skip``); prescribed particles
   with ``hold`` set are not moved by the step (their velocities act on the fluid);
2. **refill** -- uncovered nodes get equilibrium populations at the particle's surface
   velocity and the mean density of their fluid neighbours, plus (default, see
   :data:`DEFAULT_REFILL`) the non-equilibrium part of the neighbour along the
   surface normal (:func:`lbdem.coupling.kernels.refill`);
3. **boundary handling** -- the fluid-solid links are listed and moving bounce-back
   is applied on each, summing the Galilean-invariant momentum exchange force and
   torque (Wen et al. 2014; :func:`lbdem.coupling.kernels.bounce_back`; the half-way links
   of a particle whose links cannot have changed since its last scan come from its link
   list, bitwise the same: :mod:`lbdem.coupling.links`, ``link_lists``); with
   ``numerics.walls: interpolated`` sphere links use linear interpolated bounce-back
   with their exact q (:func:`lbdem.coupling.kernels.bounce_back_ibb`), and the mass
   it changes is given back to the fluid at the end of each :meth:`step` call;
4. **LB sweep** -- collide and stream every node of the box with the AA-pattern
   kernels of :mod:`lbdem.lbm.kernels` (TRT with magic 3/16 or BGK, Guo forcing; the
   box walls are half-way bounce-back in the stream table, periodic axes wrap);
5. **DEM** -- the hydrodynamic force and torque (averaged over this and the previous
   LB step when ``numerics.force_averaging``) are held fixed over ``n_sub`` DEM
   substeps of :class:`lbdem.dem.Simulation` (its contact law, integrator and walls,
   unchanged), with gravity acting as weight minus buoyancy (the DEM runs with the
   reduced gravity ``g (1 - rho_f / rho_p)``) and the lubrication correction of
   :mod:`lbdem.coupling.lubrication` evaluated at every substep.

Motion ``fixed`` and ``prescribed`` particles move kinematically (constant velocity
and angular velocity); when free particles exist they are also DEM bodies (so that
contacts with them act) with external forces cancelling gravity and the fluid, and
their state is reset every LB step.

Force timing (``numerics.force_timing``): the force a step applies (step 5) is that of
the boundary pass of the step before, computed with the velocities the particles had
during it.  With ``applied`` (default) :attr:`~CoupledSimulation.F_si` after
:meth:`~CoupledSimulation.step` is that force; with ``next`` the engine evaluates it at
the end of the step instead, right after the step's boundary pass: the force the next
step applies (the free particles' motion is the same either way).  A caller that
integrates prescribed particles itself and sets their state before every step (the
fluid packing scene, :mod:`lbdem.dem.fluid_scene`) gets with ``next`` the force for the
velocity it just gave, not that of the step before.  Measured on ten 1 mm glass spheres
resting on the floor in water (10 voxels per d, 3000 LB steps, fluid energy with its
acoustic part): with ``applied`` the grains and the box's vertical acoustic wave grow a
coupled mode (energy e-fold per ~500-600 LB steps at tau 0.505 and 0.506; +0.5 per 1000
steps without the two-step average); with ``next`` and the average it decays from tau 0.505
to 0.52 (-0.5 to -1.8 per 1000 steps; 0.503 grows, +0.6).  ``next`` without the average
decayed at one DEM step per LB step but blew up within 250 LB steps at tau 0.508 with two
(tests/test_fluid_scene_rest.py; the numbers in lbdem/dem/fluid_scene.py's TAU_STABLE).

``method: psm`` (partially saturated cells, Noble & Torczynski 1998):
:func:`lbdem.coupling.methods.simulation` (case) builds a :class:`lbdem.coupling.psm.PSMSimulation`, which
replaces steps 1-4 by a sub-sampled solid fraction and one fused PSM collide-stream
kernel and keeps step 5 and everything else.

Lattice units stay inside; every public quantity is SI (conversion only through
:class:`lbdem.units.LatticeUnits`).  Vectors (x, y, z), z up.

Measured choices (benchmarks/results/coupling.md)
-------------------------------------------------
* Refill: ``eq_neq`` and ``equilibrium`` give the same drag (moving vs fixed sphere
  within 0.01 %) and the same force noise (eq_neq 1 % lower) at Re 0.9 and 1.7;
  ``eq_neq`` is the default.
* Force averaging over two LB steps lowers the force fluctuation over a voxel crossing
  by 28-36 % (largest deviation by 28-43 %): on by default.  The average starts from a
  zero force before t = 0, so the impulse given to the particles equals the momentum
  the fluid lost.
* ``cover_momentum`` (the momentum of covered minus refilled nodes added to the
  particle force, Aidun et al. 1998) makes fluid + particle momentum conserved to
  1e-3 instead of 5e-3, but triples the force noise and doubles the Galilean error:
  off by default.
* DEM: one material (all particles one density), linear contacts with the packing
  issue's default stiffness, softened where needed so that a contact lasts at least
  :data:`CONTACT_LB_STEPS` LB steps (slow viscous systems would otherwise need
  thousands of substeps); ``n_sub = ceil(dt_LB / dt_DEM)``.  The lubrication gap
  floor is ``max(1e-3 a, 18 mu dt_sub / (4 rho_p a))`` so that the explicit damping
  stays stable at the substep.  A single particle in a fully periodic cell (SC array)
  too small for the DEM's periodic cell lists is integrated here (symplectic Euler).
* Near contact (gap below about one cell) no fluid node is left in the gap.  The
  momentum exchange uses the deviations from the rest state, so the (unphysical)
  reference pressure does not push a body onto another or onto a wall there (with
  full populations it did: -3x a sphere's excess weight at a gap of 0.3 cells); the
  lubrication correction then keeps a low-Stokes head-on approach from touching
  (measured minimum gap 0.12 cells, against contact without it).
"""

from __future__ import annotations

import math
import time as _time
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError, StabilityError
from ..lbm import kernels as lbk
from ..lbm import lattice
from ..lbm.method import Method, kernel_constants
from ..lbm.walls import scheme_name
from ..rotations import quat_multiply, quat_to_matrix
from ..units import LatticeUnits
from . import kernels as ck
from . import links as lk
from . import mapping as mp
from .defaults import DEFAULT_REFILL  # noqa: F401  (re-exported: engine.DEFAULT_REFILL)

#: default target lattice Mach number at the expected particle speed (automatic tau)
MACH_TARGET = 0.05
#: largest automatic tau
TAU_MAX = 1.0
#: smallest tau the engine accepts (below: instability of the moving-boundary scheme)
TAU_MIN = 0.505
REFILLS = {"equilibrium": ck.REFILL_EQUILIBRIUM, "eq_neq": ck.REFILL_EQ_NEQ}
PRECISIONS = {"float64": np.float64, "float32": np.float32}
#: shortest DEM contact duration, in LB steps (softer contacts than this are not needed:
#: the DEM then takes ceil(dt / (0.05 t_c)) = 2 substeps per LB step)
CONTACT_LB_STEPS = 10
#: fewest links for which the per-particle kernels run in parallel
PARALLEL_LINKS = 20000
#: fewest level-set (cylinder) particles to map for which their centre-inside tests run in
#: parallel before the serial owner updates (engine._inside_pass)
PARALLEL_MAP = 4
#: bounce-back schemes on the particle links (numerics.walls)
WALLS = ("halfway", "interpolated")
#: what F_si holds after a step (numerics.force_timing): the force the step applied, or the
#: one the next step applies (the boundary pass at the step's end)
FORCE_TIMINGS = ("applied", "next")
PHASES = ("mapping", "refill", "boundary", "lb_sweep", "dem", "diagnostics")


@dataclass
class Result:
    """Trajectories and run attributes (SI units, vectors (x, y, z)).

    ``time`` (T,) s; ``position``, ``velocity``, ``angular_velocity``, ``force``,
    ``torque`` (T, P, 3) (force and torque hydrodynamic only, N and N m);
    ``orientation`` (T, P, 4) (w, x, y, z); ``fluid_velocity`` (T, 3) the mean over the
    fluid nodes, m/s; ``attrs``: ``voxel_size``, ``dt``, ``tau``, ``steps``,
    ``wall_time_s``, ``setup_s``, ``mlups``, ``method``, ``mach_max``, ``precision``,
    ``bytes_per_node``, ``phase_times`` (dict, s), ``mass_covered``, ``mass_refilled``
    (lattice mass units: the fluid density times node volume), ``fluid_mass`` (same
    units, at the end), ``refill``, ``force_averaging``, ``force_timing``, ``dem_substeps``, ``walls``
    (``numerics.walls``), ``mass_links`` (mass the interpolated links changed, lattice
    units, before the engine gave it back).
    """

    time: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    angular_velocity: np.ndarray
    force: np.ndarray
    torque: np.ndarray
    orientation: np.ndarray
    fluid_velocity: np.ndarray
    attrs: dict = field(default_factory=dict)


def _rotate_quaternion(q, omega, dt):
    """Advance an orientation by a constant lab angular velocity over dt (exact)."""
    w = float(np.linalg.norm(omega))
    if w == 0.0:
        return q
    h = 0.5 * w * dt
    dq = np.concatenate([[math.cos(h)], math.sin(h) * np.asarray(omega) / w])
    out = quat_multiply(dq, q)
    return out / np.linalg.norm(out)


def terminal_velocity(d, rho_p, rho_f, mu, g):
    """Unbounded terminal velocity (m/s) of a sphere with Schiller-Naumann drag
    (fixed-point iteration), used only to choose tau; 0 without excess weight."""
    from ..references import cd_schiller_naumann

    gp = abs(g * (rho_p - rho_f))
    if gp == 0.0:
        return 0.0
    u = gp * d * d / (18.0 * mu)  # Stokes
    for _ in range(60):
        Re = max(rho_f * u * d / mu, 1e-12)
        u_new = math.sqrt(4.0 * gp * d / (3.0 * rho_f * cd_schiller_naumann(Re)))
        if abs(u_new - u) < 1e-10 * u_new:
            break
        u = 0.5 * (u + u_new)
    return u


#: level-set shapes of library grains, by (file, its mtime and size, grain id): the fluid
#: packing scene builds a new engine at every group insertion, and resampling every grain's
#: level set again cost seconds per rebuild (issue 10)
_SHAPES = {}
_SHAPES_MAX = 4096


def _library_shape(p, libs):
    """:class:`lbdem.dem.bodies.LevelSetShape` of a library particle spec (cached)."""
    import os

    from ..dem.bodies import LevelSetShape
    from .case import _grain_of

    try:
        st = os.stat(p.library_file)
        key = (os.path.realpath(p.library_file), st.st_mtime_ns, st.st_size, int(p.grain))
    except (OSError, TypeError, ValueError):
        key = None
    shp = _SHAPES.get(key) if key is not None else None
    if shp is None:
        shp = LevelSetShape.from_library_grain(_grain_of(p, libs))
        if key is not None:
            if len(_SHAPES) >= _SHAPES_MAX:
                _SHAPES.clear()
            _SHAPES[key] = shp
    return shp


def _outer_radius(sdf, org, h):
    """Outer radius of a level set on its grid (``sdf`` [z, y, x], grid origin ``org`` and
    spacing ``h`` (x, y, z), lattice units): the largest distance of a grid point with
    ``sdf <= 0`` from the centre plus the cell diagonal (and 1e-6).  A point farther than
    that lies in a cell whose eight corners are all positive, so the trilinear value there
    is positive: the mapping skips those nodes (:func:`lbdem.coupling.mapping.map_particles_links`)."""
    sdf = np.asarray(sdf)
    k, j, i = np.nonzero(sdf <= 0.0)
    diag = float(np.sqrt(np.sum(np.asarray(h, float) ** 2)))
    if k.size == 0:
        return 1e-6
    x = org[0] + i * h[0]
    y = org[1] + j * h[1]
    z = org[2] + k * h[2]
    return float(np.sqrt(np.max(x * x + y * y + z * z))) + diag + 1e-6


class CoupledSimulation:
    """Two-way coupled LBM-DEM simulation of one :class:`lbdem.coupling.case.Case`.

    Parameters
    ----------
    case : Case
    threads : int, optional
        numba threads (default: numba's setting).
    progress : bool
        Progress on stderr during :meth:`run`.
    static : (nz, ny, nx) bool array, optional
        Extra fixed solid nodes (``[z, y, x]``, the lattice's shape): like the nodes outside
        a ``domain.cylinder``, static walls with half-way bounce-back in the stream table,
        outside the particle links and the mapping (the packing's sleeping grains,
        :mod:`lbdem.dem.fluid_scene`).

    Attributes
    ----------
    dt, tau : float
        LB time step (s) and relaxation time.
    units : LatticeUnits
    n_sub : int
        DEM substeps per LB step.
    steps : int
        LB steps done.
    time : float
        Simulated time, s.

    Examples
    --------
    >>> from lbdem.coupling.case import case_from_dict
    >>> from lbdem.coupling.engine import CoupledSimulation
    >>> case = case_from_dict({"domain": {"size": [16e-3] * 3, "voxel_size": 1e-3,
    ...     "boundary": ["periodic"] * 3}, "fluid": {"density": 1000.0, "viscosity": 1e-3,
    ...     "tau": 1.0}, "gravity": [0, 0, 0], "particles": [{"shape": "sphere",
    ...     "diameter": 8e-3, "density": 1000.0, "position": [8e-3] * 3, "motion": "fixed"}],
    ...     "time": {"duration": 1.0, "output_interval": 0.5}})  # dt = 1/6 s here
    >>> sim = CoupledSimulation(case, progress=False)
    >>> res = sim.run()
    >>> res.position.shape  # outputs at t = 0, 0.5 and 1 s; one particle; (x, y, z)
    (3, 1, 3)
    """

    check_interval = 100
    #: case methods this class runs (``psm``: :class:`lbdem.coupling.psm.PSMSimulation`; build
    #: either with :func:`lbdem.coupling.methods.simulation`)
    methods = ("mem",)

    #: add the momentum of covered minus uncovered nodes to the particle force
    cover_momentum = False

    def __init__(self, case, *, threads=None, progress=True, static=None):
        t0 = _time.perf_counter()
        self.case = case
        self._static_extra = static
        self.progress = progress
        if threads is not None and int(threads) < 1:
            raise ParameterError(f"threads={threads} must be >= 1")
        self.threads = None if threads is None else int(threads)
        #: below this many nodes a step is too short to pay for waking threads (as lbm.Solver)
        self.serial_below = 65536
        if case.method not in self.methods:
            raise ParameterError(f"{case.source}: method = {case.method!r} is not run by "
                                 f"{type(self).__name__}; build the simulation with "
                                 "lbdem.coupling.methods.simulation(case)")
        dom, fl, num = case.domain, case.fluid, case.numerics
        self.dx = dx = float(dom.voxel_size)
        nx, ny, nz = dom.shape_xyz
        self.dims = (nz, ny, nx)
        self.N = N = nx * ny * nz
        self.periodic = np.array([bool(p) for p in dom.periodic], np.bool_)
        if num.refill not in REFILLS:
            raise ParameterError(f"{case.source}: numerics.refill = {num.refill!r}; use one of {tuple(REFILLS)}")
        self.refill_mode = REFILLS[num.refill]
        if num.walls not in WALLS:
            raise ParameterError(f"{case.source}: numerics.walls = {num.walls!r}; use one of {WALLS}")
        timing = getattr(num, "force_timing", "applied")
        if timing not in FORCE_TIMINGS:
            raise ParameterError(f"{case.source}: numerics.force_timing = {timing!r}; use one of {FORCE_TIMINGS}")
        #: F_si after a step is the force the next step applies (numerics.force_timing: next)
        self.force_next = timing == "next"
        if num.walls == "interpolated" and "mem" not in self.methods:
            raise ParameterError(f"{case.source}: numerics.walls = interpolated needs method: mem "
                                 f"(method {case.method!r} has no bounce-back links)")
        #: interpolated bounce-back on the sphere links (numerics.walls)
        self.ibb = num.walls == "interpolated"
        #: give the mass the interpolated links change back to the fluid at the end of each
        #: :meth:`step` call (uniform density; as lbdem.lbm.Solver's mass_correction)
        self.mass_correction = True
        #: mass the interpolated links added (lattice units, before the correction)
        self.mass_links = 0.0
        self._dm_pending = 0.0
        self.rho_f = float(fl.density)
        self.nu = fl.viscosity / fl.density
        tau = fl.tau if fl.tau is not None else self._auto_tau()
        self.method = Method(fl.collision, float(tau))
        self.tau = float(tau)
        #: the sphere links' scheme with ``numerics.walls: interpolated`` (lbdem.lbm.walls names):
        #: linear BFL, with the TRT curvature correction under TRT with magic 3/16
        #: (the moving links compute these weights themselves, lbdem.lbm.kernels.bfl_weights;
        #: the fixed walls' default linear-tcp, walls.INTERPOLATED, is not ported to them)
        self.ibb_scheme = "linear-tc" if scheme_name("interpolated", self.method.collision == "trt"
                                                     and abs(self.method.magic - 3.0 / 16.0) < 1e-12
                                                     ) != "linear" else "linear"
        self.units = LatticeUnits(dx=dx, nu=self.nu, tau=self.tau, rho=self.rho_f)
        self.dt = self.units.dt
        try:
            from .case import check_time_step

            check_time_step(case, self.tau)
        except ImportError:  # pragma: no cover
            pass
        if fl.precision not in PRECISIONS:
            raise ParameterError(f"{case.source}: fluid.precision = {fl.precision!r}; use float64 or float32")
        self.precision = fl.precision
        # body force, lattice units, internal axes (z, y, x)
        bf = np.array([self.units.force_density_to_lattice(v) for v in fl.body_force])
        self.body_force_lu = bf  # (x, y, z)
        self._F_int = (float(bf[2]), float(bf[1]), float(bf[0]))
        self._cst = kernel_constants(self.method, self._F_int, PRECISIONS[self.precision])

        # ---- lattice: every node of the box, walls in the stream table
        pad = [0 if self.periodic[2 - a] else 1 for a in range(3)]  # internal axes z, y, x
        shp = tuple(self.dims[a] + 2 * pad[a] for a in range(3))
        self._guard_memory(N)
        idmap = np.full(shp, -1, np.int64)
        idmap[pad[0]:pad[0] + nz, pad[1]:pad[1] + ny, pad[2]:pad[2] + nx] = np.arange(N).reshape(self.dims)
        pos = np.flatnonzero(idmap.reshape(-1) >= 0).astype(np.int64)
        # a cylinder wall: the nodes outside it stay in the (dense) node numbering but are
        # missing neighbours in the stream table, so the fluid bounces back at them half-way
        static = self._static_nodes()
        if static is not None:
            idmap[pad[0]:pad[0] + nz, pad[1]:pad[1] + ny, pad[2]:pad[2] + nx][static] = -1
        # row stride of the distributions: N plus a pad, so that the 19 rows do not start at
        # the same offset within a 4 KiB page (a 64^3 float64 box has 2 MiB rows: measured
        # 16 % slower sweeps from cache-set conflicts); the pad nodes are never touched
        isz = np.dtype(PRECISIONS[self.precision]).itemsize
        r = (N * isz) % 4096
        pad = ((2528 - r) % 4096) // isz
        self.Ns = Ns = N + pad - pad % 8
        ityp = np.int32 if 19 * Ns < 2 ** 31 - 1 else np.int64
        idx = np.empty((18, N), np.int64)
        lbk.build_table(idmap, pos, lattice.C, lattice.OPP, idx)
        del idmap, pos
        if static is not None:
            # a static node reads and writes only its own slots: isolated, it never exchanges
            # populations with the fluid (in the AA pattern a node's neighbour entries are
            # slots of that neighbour, which it would otherwise overwrite)
            sid = np.flatnonzero(static.reshape(-1))
            idx[:, sid] = np.arange(1, 19, dtype=np.int64)[:, None] * N + sid[None, :]
        self.idx = ((idx // N) * Ns + idx % N).astype(ityp)  # stride N -> Ns
        del idx
        self.tab = lbk.run_starts(self.idx, 0, N)
        self.f = np.zeros(19 * Ns, PRECISIONS[self.precision])
        ck.rest_state(self.f, Ns, N, *self._F_int)
        self.owner = np.full(self.dims, mp.FLUID, np.int32)
        if static is not None:
            self.owner[static] = mp.STATIC
        self.n_static = 0 if static is None else int(np.count_nonzero(static))

        # ---- particles
        self._setup_particles()
        P = self.P
        self.box = np.zeros((P, 6), np.int64)
        self.box_new = np.zeros((P, 6), np.int64)
        self._pcov = np.zeros((P, 3))
        self._punc = np.zeros((P, 3))
        self.momentum_covered = np.zeros(3)
        self.momentum_refilled = np.zeros(3)
        self._uncov = np.zeros(1024, np.int64)
        self._uncov_p = np.zeros(1024, np.int64)
        self._count = np.zeros(max(P, 1), np.int64)
        self._dmass = np.zeros(max(P, 1))
        self.F_lu = np.zeros((P, 3))
        self.T_lu = np.zeros((P, 3))
        self.F_prev = np.zeros((P, 3))
        self.T_prev = np.zeros((P, 3))
        self._have_prev = True  # the force before t = 0 is zero (keeps the impulse exact)
        self.F_si = np.zeros((P, 3))
        self.T_si = np.zeros((P, 3))
        self.steps = 0
        self.time = 0.0
        self.mach_max = 0.0
        self.mass_covered = 0.0
        self.mass_refilled = 0.0
        self.n_links = 0
        self.phase_times = {k: 0.0 for k in PHASES}
        self._warned = False
        #: exact mapping skip: a particle whose lattice X and rotation R are bitwise those of
        #: its last mapping, and of whose box no node was uncovered since, is not re-mapped
        #: (lbdem.coupling.mapping.map_particles_skip; the results are bitwise the same)
        self.map_skip = True
        self._map_X = np.full((P, 3), np.nan)
        self._map_R = np.full((P, 3, 3), np.nan)
        self._map_dirty = np.ones(P, np.bool_)
        #: the parallel centre-inside pass's slots and codes (mapping.inside_pass; _inside_pass)
        self._pre_off = np.full(P, -1, np.int64)
        self._pre = np.zeros(0, np.int8)
        self._pre_none_off = np.zeros(0, np.int64)
        self._pre_none = np.zeros(0, np.int8)
        #: half-way links from per-particle lists while a particle's links cannot have changed
        #: (lbdem.coupling.links; bitwise the same as scanning every step); interpolated
        #: links always scan
        self.link_lists = not self.ibb
        self._ldirty = np.ones(P, np.bool_)
        self._lk_alloc(np.zeros(P, np.int64))
        #: prescribed particles that :meth:`step` does not move (X and Q stay as the caller set
        #: them; V and Om still give their surface velocity): the fluid scene's resting grains
        self.hold = np.zeros(P, np.bool_)
        self._setup_dem()
        # initial mapping (covering at t = 0 is not a mass change of the run)
        self._map(initial=True)
        self._boundary()
        if self.force_next:
            self._forces_si()  # the first step's force (applied: evaluated after its sweep)
        self.phase_times = {k: 0.0 for k in PHASES}
        self.setup_s = _time.perf_counter() - t0

    # ------------------------------------------------------------------ setup
    def _static_nodes(self):
        """(nz, ny, nx) bool of the static wall nodes (outside ``domain.cylinder``, or given as
        ``static``), None without any."""
        cyl = self._outside_cylinder()
        ext = self._static_extra
        if ext is None:
            return cyl
        ext = np.asarray(ext, bool)
        if ext.shape != tuple(self.dims):
            raise ParameterError(f"{self.case.source}: static mask of shape {ext.shape}; the lattice is "
                                 f"{tuple(self.dims)} ([z, y, x])")
        return ext if cyl is None else (ext | cyl)

    def _outside_cylinder(self):
        """(nz, ny, nx) bool of the node centres outside ``domain.cylinder`` (None without one)."""
        R = self.case.domain.cylinder_radius
        if R is None:
            return None
        nz, ny, nx = self.dims
        r = R / self.dx
        y = np.arange(ny) + 0.5 - 0.5 * ny
        x = np.arange(nx) + 0.5 - 0.5 * nx
        out = (y[:, None] ** 2 + x[None, :] ** 2) >= r * r
        return np.broadcast_to(out, self.dims)

    def _guard_memory(self, N):
        """Stop before allocating the lattice when it cannot fit (lbdem.memory): the peak is
        the int64 neighbour table while it is converted (216 B per node) or the
        distributions with their int32 table and owner flags (19 x itemsize + 76 B)."""
        from ..memory import check_memory

        isz = np.dtype(PRECISIONS[self.precision]).itemsize
        est = int(1.1 * N * max(216, 19 * isz + 76)) + (64 << 20)
        nx, ny, nz = self.case.domain.shape_xyz
        advice = "use coarser voxels (domain.voxel_size), a smaller domain.size"
        if self.precision == "float64":
            advice += ", or fluid.precision: float32"
        check_memory(est, f"the coupled lattice of {nx} x {ny} x {nz} nodes ({self.precision})", advice)

    def _auto_tau(self):
        """tau for lattice Mach <= MACH_TARGET at the expected particle speed."""
        case = self.case
        U = 0.0
        g = float(np.linalg.norm(case.gravity))
        for p in case.particles:
            r = 0.5 * p.diameter if p.shape != "cylinder" else math.hypot(0.5 * p.diameter, 0.5 * p.length)
            U = max(U, float(np.linalg.norm(p.velocity)) + float(np.linalg.norm(p.angular_velocity)) * r)
            if p.motion == "free":
                U = max(U, terminal_velocity(p.diameter, p.density, case.fluid.density,
                                             case.fluid.viscosity, g))
        if U <= 0.0:
            return TAU_MAX
        nu_lu = MACH_TARGET / math.sqrt(3.0) * self.nu / (U * self.dx)
        tau = min(TAU_MAX, 0.5 + 3.0 * nu_lu)
        if tau < TAU_MIN:
            raise ParameterError(
                f"{case.source}: the expected particle speed {U:.3g} m/s needs tau = {tau:.4f} < {TAU_MIN} "
                f"for lattice Mach {MACH_TARGET} at voxel_size {self.dx:g} m (Re per voxel "
                f"{U * self.dx / self.nu:.3g}); refine domain.voxel_size or set fluid.tau")
        return tau

    def _setup_particles(self):
        case = self.case
        ps = case.particles
        self.P = P = len(ps)
        dx = self.dx
        self.kind = np.zeros(P, np.int64)
        self.prm = np.zeros((P, 4))
        self.bound_lu = np.zeros(P)
        self.motion = [p.motion for p in ps]
        self.free = np.array([p.motion == "free" for p in ps], np.bool_)
        self._prescribed = np.array([p.motion == "prescribed" for p in ps], np.bool_)
        self.X = np.array([p.position for p in ps], float).reshape(P, 3)
        self.V = np.array([p.velocity for p in ps], float).reshape(P, 3)
        self.Om = np.array([p.angular_velocity for p in ps], float).reshape(P, 3)
        self.Q = np.array([p.quaternion for p in ps], float).reshape(P, 4)
        if P:
            self.Q /= np.linalg.norm(self.Q, axis=1, keepdims=True)
        for k, p in enumerate(ps):
            if p.motion == "fixed":
                self.V[k] = 0.0
                self.Om[k] = 0.0
        L = np.asarray(case.domain.size, float)
        for a in range(3):
            if self.periodic[a]:
                self.X[:, a] = np.mod(self.X[:, a], L[a])
        self.volume = np.zeros(P)
        self.density = np.array([p.density for p in ps], float)
        ls_sdf, ls_off, ls_shape, ls_org, ls_h = [], [], [], [], []
        self.dem_shapes = []
        self._libs = {}
        off = 0
        for k, p in enumerate(ps):
            if p.shape == "sphere":
                from ..dem.bodies import SphereShape

                r = 0.5 * p.diameter
                self.kind[k] = mp.SPHERE
                self.prm[k, 0] = r / dx
                self.bound_lu[k] = r / dx
                self.volume[k] = 4.0 / 3.0 * math.pi * r ** 3
                self.dem_shapes.append(SphereShape(r))
            elif p.shape == "cylinder":
                from ..dem.bodies import CylinderShape

                r, hl = 0.5 * p.diameter, 0.5 * p.length
                self.kind[k] = mp.CYLINDER
                self.prm[k, 0] = r / dx
                self.prm[k, 1] = hl / dx
                self.bound_lu[k] = math.hypot(r, hl) / dx
                self.volume[k] = math.pi * r * r * p.length
                self.dem_shapes.append(CylinderShape(r, p.length))
            elif p.shape == "library":
                shp = _library_shape(p, self._libs)
                self.kind[k] = mp.LEVELSET
                self.prm[k, 0] = len(ls_off)
                sd = np.ascontiguousarray(shp.sdf, np.float64).reshape(-1)
                ls_sdf.append(sd)
                ls_off.append(off)
                off += sd.size
                ls_shape.append(shp.sdf.shape)
                ls_org.append(np.asarray(shp.origin, float) / dx)
                sp = np.asarray(shp.spacing, float)  # (dz, dy, dx)
                ls_h.append(sp[::-1] / dx)
                self.prm[k, 1] = _outer_radius(shp.sdf, ls_org[-1], ls_h[-1])
                self.bound_lu[k] = shp.bound / dx
                self.volume[k] = shp.volume
                self.dem_shapes.append(shp)
            else:
                raise ParameterError(f"{case.source}: particles[{k}].shape = {p.shape!r} is unknown")
        self.ls_sdf = np.concatenate(ls_sdf) if ls_sdf else np.zeros(1)
        self.ls_off = np.array(ls_off if ls_off else [0], np.int64)
        self.ls_shape = np.array(ls_shape if ls_shape else [(2, 2, 2)], np.int64).reshape(-1, 3)
        self.ls_org = np.array(ls_org if ls_org else [(0.0, 0.0, 0.0)], float).reshape(-1, 3)
        self.ls_h = np.array(ls_h if ls_h else [(1.0, 1.0, 1.0)], float).reshape(-1, 3)
        self.R = quat_to_matrix(self.Q, normalise=False).reshape(P, 3, 3)
        self.mass = self.density * self.volume

    def _setup_dem(self):
        """A DEM Simulation holding every particle, when any is free."""
        self.dem = None
        self.n_sub = 1
        self._lub = None
        self._single = False
        if not self.free.any():
            return
        from ..dem import Material, Simulation
        from ..dem.walls import CYLINDER_SIDE, PLANE, Container

        case = self.case
        rho_p = set(float(d) for d, f in zip(self.density, self.free) if f)
        if len(rho_p) > 1 or len(set(self.density)) > 1:
            raise ParameterError(f"{case.source}: particles of different densities {sorted(set(self.density))} "
                                 "are not supported by the DEM coupling (one material); use one density")
        rho_p = float(self.density[0])
        g = np.asarray(case.gravity, float)
        self.g_reduced = g * (1.0 - self.rho_f / rho_p)
        L = np.asarray(case.domain.size, float)
        walls = []
        for a in range(3):
            if self.periodic[a]:
                continue
            for side, nrm in ((0.0, 1.0), (L[a], -1.0)):
                pt = np.zeros(3)
                n = np.zeros(3)
                pt[a], n[a] = side, nrm
                walls.append((PLANE, tuple(pt), tuple(n), 0.0))
        R_cyl = case.domain.cylinder_radius
        if R_cyl is not None:  # the fluid's cylinder wall for the DEM contacts too (x, y are walls)
            walls = [w for w in walls if w[2][2] != 0.0]  # the z planes only
            walls.append((CYLINDER_SIDE, (0.5 * L[0], 0.5 * L[1], 0.0), (0.0, 0.0, 1.0), float(R_cyl)))
        cont = Container("box", (0.0, 0.0, 0.0), L, tuple(bool(v) for v in self.periodic), walls)
        mat = Material(rho_p, law="linear")
        H = float(L[2])
        if self.P == 1 and self.periodic.all():
            # a single particle in a fully periodic cell (an SC array) has no contacts to
            # resolve: integrated directly (this was reached through the DEM's refusal of a
            # cell under 3 (d + skin); since the DEM allows 2 it must be asked for: through the
            # DEM's substeps the free sphere of test_coupling_engine's momentum check drifted
            # 2.8 % instead of 0.4 %)
            self._single = True
            self._inertia_body = np.asarray(self.dem_shapes[0].moments, float) * rho_p
            return
        try:
            probe = Simulation(self.dem_shapes, mat, cont, gravity=self.g_reduced, bed_height=H,
                               progress=False, threads=1)
        except ParameterError as exc:
            raise ParameterError(f"{case.source}: {exc}") from None
        if probe.contact_duration_central < CONTACT_LB_STEPS * self.dt:
            # the gravity-based default stiffness resolves contacts far below the LB step
            # (slow, viscous systems): soften it to a contact duration of CONTACT_LB_STEPS
            # LB steps (t_c ~ 1 / sqrt(k)); forces on the particles are of the fluid's scale
            k = probe.stiffness * (probe.contact_duration_central / (CONTACT_LB_STEPS * self.dt)) ** 2
            mat = Material(rho_p, law="linear", stiffness=k)
            probe = Simulation(self.dem_shapes, mat, cont, gravity=self.g_reduced, bed_height=H,
                               progress=False, threads=1)
        self.dem_stiffness = probe.stiffness
        self.contact_duration = probe.contact_duration_central
        n_sub = case.numerics.dem_substeps
        if n_sub is None:
            n_sub = max(1, int(math.ceil(self.dt / probe.dt - 1e-9)))
        self.n_sub = int(n_sub)
        dem_dt = self.dt / self.n_sub
        if dem_dt > probe.dt_critical:
            raise ParameterError(
                f"{case.source}: numerics.dem_substeps = {self.n_sub} gives a DEM step {dem_dt:.3g} s above the "
                f"stable {probe.dt_critical:.3g} s; use at least {math.ceil(self.dt / probe.dt_critical)}")
        sim = Simulation(self.dem_shapes, mat, cont, gravity=self.g_reduced, dt=dem_dt, bed_height=H,
                         progress=False, threads=1)
        sim.add(np.arange(self.P), self.X, self.Q, self.V, self.Om)
        sim.external = self._external
        self.dem = sim
        self._F_ext = np.zeros((self.P, 3))
        self._T_ext = np.zeros((self.P, 3))
        if case.numerics.lubrication:
            try:
                from . import lubrication as lub
            except ImportError:
                lub = None
            if lub is not None and hasattr(lub, "lubrication_forces"):
                self._lub = lub
        self._is_sphere = np.array([k == mp.SPHERE for k in self.kind], np.bool_)
        self._radius = np.where(self._is_sphere, self.prm[:, 0] * self.dx, 0.0)
        self.lub_gap_min = None
        if self._lub is not None and self._is_sphere.any():
            # the explicit lubrication damping c = 6 pi mu a^2 / h is stable for
            # dt_sub < 4 rho_p a h / (9 mu) (sphere-wall, lubrication.critical_time_step);
            # the gap floor is 1e-3 a (surface roughness) unless the DEM substep needs a
            # larger one: h_min = 2 x 9 mu dt_sub / (4 rho_p a) (a factor 2 of margin)
            a = float(self._radius[self._is_sphere].min())
            h_stable = 2.0 * 9.0 * case.fluid.viscosity * dem_dt / (4.0 * rho_p * a)
            self.lub_gap_min = max(1e-3 * a, h_stable)

    def _external(self, sim):
        """DEM external force: frozen hydrodynamic force + lubrication (+ cancelling
        forces on fixed / prescribed bodies)."""
        F = self._F_ext.copy()
        T = self._T_ext.copy()
        if self._lub is not None:
            Fl = np.zeros((self.P, 3))
            Tl = np.zeros((self.P, 3))
            L = np.asarray(self.case.domain.size, float)
            self._lub.lubrication_forces(sim.positions, sim.velocities, sim.omegas, self._radius,
                                         self._is_sphere, ~self.periodic, L, self.periodic,
                                         self.case.fluid.viscosity, self.dx, Fl, Tl, gap_min=self.lub_gap_min)
            Fl[~self.free] = 0.0
            Tl[~self.free] = 0.0
            F += Fl
            T += Tl
        return F, T

    # ------------------------------------------------------------------ pieces
    def _lattice_state(self):
        """Particle state in lattice units: X (unwrapped as stored), V, Omega."""
        dx, dt = self.dx, self.dt
        return self.X / dx, self.V * dt / dx, self.Om * dt

    def _map(self, initial=False):
        Xl, Vl, Oml = self._lattice_state()
        nz, ny, nx = self.dims
        per = self.periodic.astype(np.int64)
        mp.bounding_boxes(Xl, self.bound_lu, np.array(self.dims, np.int64), per, self.box_new)
        if initial:
            self.box[:] = self.box_new
            self.box[:, 1::2] = self.box[:, 0::2]  # empty old boxes
        t0 = _time.perf_counter()
        while True:
            self._pcov[:] = 0.0
            if initial or not self.map_skip:
                frozen = np.zeros(self.P, np.bool_)
                self._map_dirty[:] = True
            else:
                frozen = (np.all(Xl == self._map_X, axis=1)
                          & np.all((self.R == self._map_R).reshape(self.P, 9), axis=1))
            if initial or not self.map_skip:
                self._ldirty[:] = True
            pre_off, pre = self._inside_pass(Xl, per, frozen)
            nu, ncov, mcov = mp.map_particles_links(self.owner, per, Xl, self.kind, self.prm, self.R, self.ls_sdf,
                                                    self.ls_off, self.ls_shape, self.ls_org, self.ls_h, self.box,
                                                    self.box_new, self.f, self.Ns, self._uncov, self._uncov_p,
                                                    self._swapped(), *self._F_int, self._pcov, initial,
                                                    frozen, self._map_dirty, self._ldirty, pre_off, pre)
            self._map_X[:] = Xl
            self._map_R[:] = self.R
            if nu >= 0:
                break
            # overflow: the owners are already updated, the list is not; collect all UNCOVERED
            bad = np.flatnonzero(self.owner.reshape(-1) == mp.UNCOVERED)
            self._uncov = np.zeros(2 * bad.size + 1024, np.int64)
            self._uncov_p = np.zeros_like(self._uncov)
            # the particle of each: nearest centre (rare path)
            self._uncov[:bad.size] = bad
            k = bad // (ny * nx)
            j = (bad // nx) % ny
            i = bad % nx
            pts = np.stack([i + 0.5, j + 0.5, k + 0.5], axis=1)
            d = pts[:, None, :] - Xl[None, :, :]
            for a in range(3):
                if per[a]:
                    n = (nx, ny, nz)[a]
                    d[..., a] -= n * np.round(d[..., a] / n)
            self._uncov_p[:bad.size] = np.argmin(np.sum(d * d, axis=2), axis=1)
            nu = bad.size
            mcov = 0.0
            break
        self.box[:] = self.box_new
        t1 = _time.perf_counter()
        if not initial:
            self.mass_covered += mcov
        madd = 0.0
        self._punc[:] = 0.0
        if nu > 0:
            madd = ck.refill(self.f, self.Ns, self._swapped(), self.owner, per, self._uncov, self._uncov_p, nu,
                             Xl, Vl, Oml, self.refill_mode, *self._F_int, self._punc,
                             float(self.method.omega_plus), float(self.method.omega_minus))
        if initial:
            self._pcov[:] = 0.0
        self.momentum_covered += self._pcov.sum(axis=0)
        self.momentum_refilled += self._punc.sum(axis=0)
        self.mass_refilled += madd
        t2 = _time.perf_counter()
        t3 = _time.perf_counter()
        if not initial:
            self.phase_times["mapping"] += (t1 - t0) + (t3 - t2)
            self.phase_times["refill"] += t2 - t1
        return nu

    def _inside_pass(self, Xl, per, frozen):
        """The centre-inside tests of this mapping's level-set (and cylinder) particles, in
        parallel (:func:`lbdem.coupling.mapping.inside_pass`) when several threads and at least
        :data:`PARALLEL_MAP` such particles to visit make it pay; else empty arrays (the
        serial mapping tests them itself).  The owners are bitwise the same either way."""
        import numba

        none = (self._pre_none_off, self._pre_none)
        if numba.get_num_threads() < 2 or self.P < PARALLEL_MAP:
            return none
        visit = (self.kind != mp.SPHERE) & ~(frozen & ~self._map_dirty)
        if np.count_nonzero(visit) < PARALLEL_MAP:
            return none
        nz, ny, nx = self.dims
        tot = mp.inside_offsets(per, self.kind, self.box, self.box_new, np.array([nx, ny, nz], np.int64), frozen,
                                self._map_dirty, self._pre_off)
        if self._pre.shape[0] < tot:
            self._pre = np.empty(tot + tot // 4, np.int8)
        mp.inside_pass(self.owner, per, Xl, self.kind, self.prm, self.R, self.ls_sdf, self.ls_off, self.ls_shape,
                       self.ls_org, self.ls_h, self.box, self.box_new, self._pre_off, self._pre)
        return self._pre_off, self._pre

    def _lk_alloc(self, counts):
        """Link-list slots for ``counts`` links per particle (plus 25 % and 64); every list
        is invalid until the particle's next scan."""
        P = self.P
        cap = (np.asarray(counts, np.int64) * 5) // 4 + 64 if P else np.zeros(0, np.int64)
        self._lk_cap = cap
        self._lk_off = (np.cumsum(cap) - cap).astype(np.int64)
        self._lk_n = np.full(max(P, 1), -1, np.int64)
        tot = int(cap.sum()) if P else 0
        self._lk_ns = np.zeros(max(tot, 1), np.int64)
        self._lk_nf = np.zeros(max(tot, 1), np.int64)
        self._lk_q = np.zeros(max(tot, 1), np.int8)
        self._lk_t = np.zeros(max(tot, 1), np.int32)
        self._ldirty[:] = True

    def _parallel_particles(self):
        """Run the per-particle kernels in parallel? (several particles and enough links
        to pay for waking the threads: measured, a parallel region costs tens of us, far
        more on a loaded machine)"""
        import numba

        return self.P >= 2 * numba.get_num_threads() and self.n_links >= PARALLEL_LINKS

    def _moving(self):
        """Can the geometry change? (free particles, or any non-zero velocity)"""
        return bool(self.free.any() or np.any(self.V != 0.0) or np.any(self.Om != 0.0))

    def _swapped(self):
        """True after an even sweep (the AA layout then holds post-collision values)."""
        return self.steps % 2 == 1

    def _boundary(self):
        t0 = _time.perf_counter()
        Xl, Vl, Oml = self._lattice_state()
        if self.ibb:
            fn = ck.bounce_back_ibb if self._parallel_particles() else ck.bounce_back_ibb_serial
            fn(self.owner, self.periodic.astype(np.int64), Xl, self.box, self.kind, self.prm, self.f, self.Ns,
               self._swapped(), Vl, Oml, self.F_lu, self.T_lu, self._count, self.idx, self._dmass,
               self.ibb_scheme == "linear-tc", self.tau)
            dm = float(self._dmass[:self.P].sum())
            self.mass_links += dm
            self._dm_pending += dm
        elif self.link_lists:
            fn = lk.bounce_back_listed if self._parallel_particles() else lk.bounce_back_listed_serial
            fn(self.owner, self.periodic.astype(np.int64), Xl, self.box, self.kind, self.prm, self.f, self.Ns,
               self._swapped(), Vl, Oml, self.F_lu, self.T_lu, self._count, self._ldirty, self._lk_off,
               self._lk_cap, self._lk_n, self._lk_ns, self._lk_nf, self._lk_q, self._lk_t)
            if self.P and np.any((self._lk_n[:self.P] < 0) & (self._count[:self.P] > self._lk_cap)):
                # some lists did not fit: room for every particle's links (+25 %), scanned next step
                self._lk_alloc(self._count[:self.P])
        else:
            fn = ck.bounce_back if self._parallel_particles() else ck.bounce_back_serial
            fn(self.owner, self.periodic.astype(np.int64), Xl, self.box, self.kind, self.prm, self.f, self.Ns,
               self._swapped(), Vl, Oml, self.F_lu, self.T_lu, self._count)
        self.n_links = int(self._count[:self.P].sum())
        self.phase_times["boundary"] += _time.perf_counter() - t0

    def _sweep(self):
        t0 = _time.perf_counter()
        if self.steps % 2 == 0:
            lbk.aa_even(self.f, self.Ns, 0, self.N, self._cst)
        else:
            lbk.aa_odd(self.f, self.idx, self.tab, self.Ns, 0, self.N, self._cst)
        dt = _time.perf_counter() - t0
        self.phase_times["lb_sweep"] += dt
        self.steps += 1
        self.time = self.steps * self.dt

    def _forces_si(self):
        if self.cover_momentum:
            # momentum of the fluid a particle covered minus that of the nodes it uncovered
            # (refilled) in the last mapping goes to the particle (Aidun, Lu & Ding 1998)
            self.F_lu += self._pcov - self._punc
        if self.case.numerics.force_averaging and self._have_prev:
            F = 0.5 * (self.F_lu + self.F_prev)
            T = 0.5 * (self.T_lu + self.T_prev)
        else:
            F, T = self.F_lu, self.T_lu
        self.F_prev[:] = self.F_lu
        self.T_prev[:] = self.T_lu
        self._have_prev = True
        self.F_si = self.units.force_to_si(F)
        self.T_si = self.units.force_to_si(T) * self.dx

    def _move(self):
        """Advance the particles by one LB step."""
        t0 = _time.perf_counter()
        dt = self.dt
        L = np.asarray(self.case.domain.size, float)
        nonfree = ~self.free
        if self._single:
            # one free body in a fully periodic cell: symplectic Euler with the frozen force
            k = 0
            m = self.mass[k]
            self.V[k] += (self.F_si[k] / m + self.g_reduced) * dt
            self.X[k] += self.V[k] * dt
            R = self.R[k]
            I = R @ np.diag(self._inertia_body) @ R.T
            Lm = I @ self.Om[k]
            self.Om[k] += np.linalg.solve(I, self.T_si[k] - np.cross(self.Om[k], Lm)) * dt
            self.Q[k] = _rotate_quaternion(self.Q[k], self.Om[k], dt)
        if self.dem is not None:
            sim = self.dem
            self._F_ext[:] = self.F_si
            self._T_ext[:] = self.T_si
            if nonfree.any():
                self._F_ext[nonfree] = -self.mass[nonfree, None] * self.g_reduced[None, :] - self.F_si[nonfree]
                self._T_ext[nonfree] = -self.T_si[nonfree]
            sim.step(self.n_sub)
            fr = self.free
            self.X[fr] = sim.positions[fr]
            self.V[fr] = sim.velocities[fr]
            self.Om[fr] = sim.omegas[fr]
            self.Q[fr] = sim.quaternions[fr]
        mv = self._prescribed & ~self.hold
        if mv.any():
            # the prescribed particles (not held), vectorised (was a Python loop: ~0.3 ms per
            # particle and LB step); the rotation as _rotate_quaternion, row by row
            k = np.flatnonzero(mv)
            self.X[k] += self.V[k] * dt
            om = self.Om[k]
            w = np.sqrt(np.sum(om * om, axis=1))
            r = w != 0.0
            if r.any():
                kr, om, w = k[r], om[r], w[r]
                h = 0.5 * w * dt
                dq = np.concatenate([np.cos(h)[:, None], np.sin(h)[:, None] * om / w[:, None]], axis=1)
                out = quat_multiply(dq, self.Q[kr])
                self.Q[kr] = out / np.sqrt(np.sum(out * out, axis=1))[:, None]
        for a in range(3):
            if self.periodic[a]:
                self.X[:, a] = np.mod(self.X[:, a], L[a])
        if self.dem is not None and nonfree.any():
            sim = self.dem
            xs = sim.positions.copy()
            xs[nonfree] = self.X[nonfree]
            sim.positions = xs
            qs = sim.quaternions.copy()
            qs[nonfree] = self.Q[nonfree]
            sim.quaternions = qs
            vs = sim.velocities.copy()
            vs[nonfree] = self.V[nonfree]
            sim.velocities = vs
            ws = sim.omegas.copy()
            ws[nonfree] = self.Om[nonfree]
            sim.omegas = ws
        if self.P:
            self.R = quat_to_matrix(self.Q, normalise=False).reshape(self.P, 3, 3)
        self.phase_times["dem"] += _time.perf_counter() - t0

    def _check_particles(self):
        if not self.P:
            return
        if not (np.all(np.isfinite(self.X)) and np.all(np.isfinite(self.V)) and np.all(np.isfinite(self.Om))
                and np.all(np.isfinite(self.F_si))):
            raise StabilityError(
                f"{self.case.source}: particle state (position/velocity/force) became NaN/Inf at t = "
                f"{self.time:.4g} s (step {self.steps}); lower the particle speed or raise tau")
        Xl, Vl, Oml = self._lattice_state()
        s = np.linalg.norm(Vl, axis=1) + np.linalg.norm(Oml, axis=1) * self.bound_lu
        smax = float(s.max())
        num = self.case.numerics
        if smax > num.guard_particle_speed:
            k = int(np.argmax(s))
            raise StabilityError(
                f"{self.case.source}: particle {k} surface speed {smax:.3g} (lattice units) exceeds "
                f"guard_particle_speed = {num.guard_particle_speed:g} at t = {self.time:.4g} s; lower tau "
                f"(now {self.tau:.4g}) or refine the voxels")
        if smax > num.warn and not self._warned:
            self._warned = True
            warnings.warn(f"{self.case.source}: particle surface speed {smax:.3g} lattice units exceeds "
                          f"{num.warn:g} at t = {self.time:.4g} s (accuracy degrades; the run stops above "
                          f"{num.guard_particle_speed:g})", stacklevel=3)

    def fluid_sums(self):
        """Fluid diagnostics (lattice units): dict with ``u_mean`` (x, y, z), ``momentum``
        (x, y, z, sum of rho u over the fluid nodes), ``mass`` (sum of rho), ``mach_max``,
        ``n_fluid``; raises StabilityError on NaN/Inf."""
        t0 = _time.perf_counter()
        s = ck.fluid_sums(self.f, self.Ns, self.owner, self._swapped(), *self._F_int)
        self.phase_times["diagnostics"] += _time.perf_counter() - t0
        nfl = max(s[9], 1.0)
        if s[8] > 0 or not np.all(np.isfinite(s[:8])):
            raise StabilityError(
                f"{self.case.source}: the fluid state became NaN/Inf at {int(s[8])} nodes at t = {self.time:.4g} s "
                f"(step {self.steps}, tau = {self.tau:.4g}); raise tau or lower the driving")
        mach = math.sqrt(max(s[7], 0.0)) * math.sqrt(3.0)
        self.mach_max = max(self.mach_max, mach)
        if mach > self.case.numerics.guard_mach:
            raise StabilityError(
                f"{self.case.source}: fluid Mach number {mach:.3g} exceeds guard_mach = "
                f"{self.case.numerics.guard_mach:g} at t = {self.time:.4g} s; lower the driving or raise tau")
        return {"u_mean": s[0:3] / nfl, "momentum": s[3:6].copy(), "mass": float(s[9] + s[6]),
                "mach_max": mach, "n_fluid": int(s[9])}

    # ------------------------------------------------------------------ stepping
    def step(self, n=1):
        """Advance ``n`` LB steps (mapping, refill, boundary, sweep, DEM)."""
        import numba

        old = numba.get_num_threads()
        threads = self.threads
        if threads is None and self.N < self.serial_below:
            threads = 1
        if threads is not None:
            numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
        try:
            for _ in range(int(n)):
                self._sweep()
                if not self.force_next:
                    self._forces_si()
                self._move()
                if self._moving():
                    self._map()
                self._boundary()
                if self.force_next:
                    # the same force as after the next sweep (the sweep does not change the
                    # boundary pass's sums), evaluated now: see numerics.force_timing
                    self._forces_si()
                self._check_particles()
                if self.steps % self.check_interval == 0:
                    self.fluid_sums()
            self._correct_mass()
        finally:
            numba.set_num_threads(old)

    def _correct_mass(self):
        """Give the mass the interpolated links changed since the last call back to the
        fluid nodes (rest populations, uniformly)."""
        dm, self._dm_pending = self._dm_pending, 0.0
        if not (self.ibb and self.mass_correction) or dm == 0.0:
            return
        nfl = int(np.count_nonzero(self.owner == mp.FLUID))
        if nfl:
            ck.add_rest_fluid(self.f, self.owner, self.f.dtype.type(-dm / nfl))

    def _record(self, rec):
        fs = self.fluid_sums()
        u = fs["u_mean"] * self.dx / self.dt
        rec["time"].append(self.time)
        rec["position"].append(self.X.copy())
        rec["velocity"].append(self.V.copy())
        rec["angular_velocity"].append(self.Om.copy())
        rec["force"].append(self.F_si.copy())
        rec["torque"].append(self.T_si.copy())
        rec["orientation"].append(self.Q.copy())
        rec["fluid_velocity"].append(u)

    def run(self, *, checkpoint_every=None, checkpoint_dir=None, on_output=None):
        """Run to ``case.time.duration``; outputs every whole number of LB steps nearest
        ``case.time.output_interval``.

        Parameters
        ----------
        checkpoint_every : float, optional
            Simulated seconds between checkpoints (written to ``checkpoint_dir`` with
            :func:`lbdem.coupling.output.save_checkpoint`).
        on_output : callable, optional
            ``on_output(sim)`` at every output.

        Returns
        -------
        Result
        """
        from ..progress import Progress

        case = self.case
        n_out = max(1, int(round(case.time.output_interval / self.dt)))
        n_total = int(round(case.time.duration / self.dt))
        n_ck = None if checkpoint_every is None else max(1, int(round(checkpoint_every / self.dt)))
        rec = {k: [] for k in ("time", "position", "velocity", "angular_velocity", "force", "torque",
                               "orientation", "fluid_velocity")}
        if self.steps % n_out == 0:
            self._record(rec)
        prog = Progress("coupled LBM-DEM", total=n_total, enabled=self.progress)
        t0 = _time.perf_counter()
        sweep0 = self.phase_times["lb_sweep"]
        steps0 = self.steps
        while self.steps < n_total:
            nxt = min(n_total, (self.steps // n_out + 1) * n_out)
            if n_ck is not None:
                nxt = min(nxt, (self.steps // n_ck + 1) * n_ck)
            self.step(nxt - self.steps)
            if self.steps % n_out == 0 or self.steps == n_total:
                self._record(rec)
                if on_output is not None:
                    on_output(self)
            if n_ck is not None and self.steps % n_ck == 0 and checkpoint_dir is not None:
                from pathlib import Path

                from .output import save_checkpoint

                save_checkpoint(self.state_dict(), Path(checkpoint_dir) / "checkpoint.h5")
            prog.update(self.steps, time=f"{self.time:.4g} s")
        wall = _time.perf_counter() - t0
        prog.close(f"{self.steps - steps0} LB steps in {wall:.1f} s")
        sweep = self.phase_times["lb_sweep"] - sweep0
        n_fluid = self.N - int(np.count_nonzero(self.owner >= 0)) - self.n_static
        itemsize = np.dtype(PRECISIONS[self.precision]).itemsize
        attrs = {
            "voxel_size": self.dx, "dt": self.dt, "tau": self.tau, "steps": self.steps,
            "wall_time_s": wall, "setup_s": self.setup_s,
            "mlups": n_fluid * (self.steps - steps0) / sweep / 1e6 if sweep > 0 else 0.0,
            "method": case.method, "mach_max": self.mach_max, "precision": self.precision,
            "bytes_per_node": float(19 * itemsize + self.idx.dtype.itemsize * 18 + 4
                                    + self.tab.nbytes / self.N),
            "phase_times": dict(self.phase_times), "mass_covered": self.mass_covered,
            "mass_refilled": self.mass_refilled, "refill": case.numerics.refill,
            "force_averaging": bool(case.numerics.force_averaging), "dem_substeps": self.n_sub,
            "force_timing": "next" if self.force_next else "applied",
            "collision": self.method.collision, "walls": case.numerics.walls,
            "mass_links": self.mass_links,
        }
        arr = {k: np.array(v) for k, v in rec.items()}
        P = self.P
        return Result(time=arr["time"], position=arr["position"].reshape(-1, P, 3),
                      velocity=arr["velocity"].reshape(-1, P, 3),
                      angular_velocity=arr["angular_velocity"].reshape(-1, P, 3),
                      force=arr["force"].reshape(-1, P, 3), torque=arr["torque"].reshape(-1, P, 3),
                      orientation=arr["orientation"].reshape(-1, P, 4),
                      fluid_velocity=arr["fluid_velocity"].reshape(-1, 3), attrs=attrs)

    # ------------------------------------------------------------------ restart
    def state_dict(self):
        """Everything needed to continue the run (contact history of the DEM excepted:
        contacts restart without their tangential spring)."""
        d = {"f": self.f, "owner": self.owner, "X": self.X, "V": self.V, "Om": self.Om, "Q": self.Q,
             "F_lu": self.F_lu, "T_lu": self.T_lu,
             "F_prev": self.F_prev, "T_prev": self.T_prev, "F_si": self.F_si, "T_si": self.T_si,
             "have_prev": int(self._have_prev), "box": self.box, "steps": int(self.steps),
             "mach_max": float(self.mach_max), "mass_covered": float(self.mass_covered),
             "mass_refilled": float(self.mass_refilled), "tau": float(self.tau), "dt": float(self.dt)}
        if self.dem is not None:
            # the DEM's velocity-Verlet state: the forces of the last substep (the next
            # substep's first half-kick uses them) and the body-frame angular momentum
            d.update(dem_F=self.dem._F, dem_T=self.dem._T, dem_Lb=self.dem._Lb,
                     dem_skip_first=int(bool(self.dem._skip_first)))
        try:
            from .case import case_hash

            d["case_hash"] = case_hash(self.case)
        except ImportError:  # pragma: no cover
            pass
        return {k: (np.array(v, copy=True) if isinstance(v, np.ndarray) else v) for k, v in d.items()}

    def load_state_dict(self, d):
        """Restore a state written by :meth:`state_dict` (same case)."""
        if "case_hash" in d:
            from .case import case_hash

            h = d["case_hash"]
            h = h.decode() if isinstance(h, bytes) else str(h)
            if h != case_hash(self.case):
                raise ParameterError(f"{self.case.source}: the checkpoint was written for another case")
        if abs(float(d["tau"]) - self.tau) > 1e-12:
            raise ParameterError(f"checkpoint tau {float(d['tau'])} differs from the case's {self.tau}")
        self.f[:] = np.asarray(d["f"]).astype(self.f.dtype)
        self.owner[:] = np.asarray(d["owner"])
        for k in ("X", "V", "Om", "Q", "F_lu", "T_lu", "F_prev", "T_prev", "F_si", "T_si"):
            getattr(self, k)[:] = np.asarray(d[k])
        self.box[:] = np.asarray(d["box"])
        self._have_prev = bool(int(d["have_prev"]))
        self.steps = int(d["steps"])
        self.time = self.steps * self.dt
        self.mach_max = float(d["mach_max"])
        self.mass_covered = float(d["mass_covered"])
        self.mass_refilled = float(d["mass_refilled"])
        self.R = quat_to_matrix(self.Q, normalise=False).reshape(self.P, 3, 3)
        if self.dem is not None:
            self.dem.positions = self.X
            self.dem.quaternions = self.Q
            self.dem.velocities = self.V
            self.dem.omegas = self.Om
            if "dem_F" in d:  # restore the Verlet forces instead of re-evaluating them
                self.dem._F[:] = np.asarray(d["dem_F"])
                self.dem._T[:] = np.asarray(d["dem_T"])
                self.dem._Lb[:] = np.asarray(d["dem_Lb"])
                self.dem._skip_first = bool(int(d["dem_skip_first"]))
                self.dem._forces_valid = True
        self._map_dirty[:] = True  # the owners were set from outside: map every particle next
        self._ldirty[:] = True  # and scan their links
        ml = self.mass_links
        self._boundary()  # the links of the restored geometry (idempotent)
        self.mass_links, self._dm_pending = ml, 0.0  # (a repeated interpolated pass changes nothing)

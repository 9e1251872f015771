"""The DEM simulation: bodies, contacts, container, time stepping.

Example
-------
>>> import numpy as np
>>> from lbdem.dem import Material, Container, SphereShape, Simulation
>>> sim = Simulation([SphereShape(0.5e-3)], Material(2500.0, law="linear"),
...                  Container.box((0, 0, 0), (5e-3, 5e-3, 10e-3)), progress=False)
>>> idx = sim.add([0], [[2.5e-3, 2.5e-3, 2e-3]])
>>> out = sim.run(max_time=0.5)
>>> out["reason"], round(float(sim.positions[0, 2]) * 1e3, 2)
('rest', 0.5)

Time step and stiffness
-----------------------
- Default stiffness (``Material(stiffness=None)`` / ``youngs_modulus=None``): from
  the largest contact force of a settled bed of height ``bed_height`` (default: the
  container's height; 20 grain sizes for an open cylinder),
  ``F_max = 3.6 rho |g| H d^2`` (:func:`lbdem.dem.bodies.default_normal_load`, from
  the largest settled contact force measured in a 1,000-sphere pour), such that
  ``F_max`` compresses a contact by 0.4 % of the largest grain size d (measured:
  0.33 % in that pour, 0.2-0.3 % in small pours of spheres, cylinders, ellipsoids).
- Contact duration: linear ``t_c = pi sqrt(m*/k_n)``; Hertz
  ``t_c = 2.87 (m*^2 / (R* E*^2 v_ref))^(1/5)`` at ``v_ref = max(sqrt(2 |g| H), 0.1
  m/s)``, with ``R*`` half the smallest radius and ``m*`` half an effective mass:
  ``contact_duration`` (the shortest, worst case) uses the smallest effective mass
  through translation or rotation (``I_k / lever_k^2``: a contact at the largest
  lever, normal across it, on a non-spherical body); ``contact_duration_central``
  uses the smallest mass (a contact through the centre, exact for spheres).
- ``dt = min(dt_fraction * t_c_central, worst_fraction * t_c)`` (defaults 0.05 and
  0.1: every contact through the centre is resolved by >= 20 steps and the worst
  lever contact by >= 10; spheres: 0.05 t_c; for Hertz also at most 0.2 Rayleigh
  times).  Elongated library sand grains have a rotational effective mass ~1/4 of
  their mass, so their worst-case t_c is ~1.9x shorter than the central one and
  ``dt`` is ~0.094 t_c (0.05 t_c before this rule: half the steps for the same
  pour).  ``dt_critical = 0.2 t_c`` (Hertz: at most one Rayleigh time) is the
  stable limit enforced: the single undamped contact limit ``2 sqrt(m*/k)`` =
  0.64 t_c divided by sqrt(10) for a body pressed by ~10 contacts at once. A larger
  user ``dt`` raises ParameterError.

Stability guard
---------------
Every ``check_interval`` steps the mechanical energy (kinetic + elastic) is compared
with its value at the last insertion plus the work done since by gravity and the
external forces: contacts only dissipate, so growth beyond 5 % of the largest energy
seen plus the energy of lifting every body by 5 % of its size raises
StabilityError naming dt and the stiffness.  Initial
overlaps are released at a bounded speed (see :mod:`lbdem.dem.contact`).

NaN/Inf guard: every step, the integrator's last pass sums each body's position,
velocity, angular momentum and orientation (ten additions per body, no measurable
cost) and stops the run at the first step that leaves one non-finite; external
forces are checked when they are applied.  The StabilityError names the step, the
body, what became non-finite and the likely cause (a time step above the stable
limit, bodies inserted overlapping, energy growth seen at the last check, or the
external force model), so that no NaN ever reaches a result.
"""

from __future__ import annotations

import math
import time as _time

import numpy as np

from ..errors import ParameterError, StabilityError
from ..progress import Progress
from ..rotations import quat_to_matrix
from . import bodies as _b
from .broadphase import build_pairs, carry_history, check_periodic, transpose
from .contact import HIST, NODE_LIST_CAPACITY, damping_for_restitution, pair_forces
from .integrate import advance, second_half
from .records import LAW_HERTZ, LAW_LINEAR, Bodies, Frame, Pairs, Params, Walls


def oversubscribed():
    """True while the load average exceeds the cores + 0.5: several numba threads then
    cost more in per-step barriers than they gain (measured 9x slower with 2 threads at
    load 7 on 2 cores), so the DEM and the fluid scene's LB steps fall back to one."""
    import os

    return hasattr(os, "getloadavg") and os.getloadavg()[0] > (os.cpu_count() or 1) + 0.5


class Simulation:
    """Rigid-body DEM of spheres, cylinders and level-set grains in a container.

    Parameters
    ----------
    shapes : list of SphereShape, CylinderShape, LevelSetShape
        The shape table; bodies refer to it by index (``shape_ids``).
    material : Material
        One material for all bodies and the walls.
    container : Container
    gravity : (gx, gy, gz), m/s^2
    dt : float, optional
        Time step, s. None: ``min(dt_fraction * t_c,central, worst_fraction * t_c)``
        (module docs). A value above :attr:`dt_critical` raises ParameterError.
    dt_fraction : float
        Default time step as a fraction of the central contact duration
        (:attr:`contact_duration_central`).
    worst_fraction : float
        ... and at most this fraction of the worst-case contact duration
        (:attr:`contact_duration`, rotation included).
    threads : int, optional
        numba threads (default: all, or 1 while the load average exceeds the
        number of cores: parallel steps then wait on each other's time slices).
    bed_height : float, optional
        Expected height of the settled bed, m, for the default stiffness (default:
        the container height, or 20 grain sizes if it is open).
    skin : float, optional
        Verlet-list skin, m (default 0.2 times the smallest body size).
    cap_fraction : float
        Initial-overlap threshold as a fraction of the smaller body size (0.02).
    check_interval : int
        Steps between energy (stability) checks; NaN/Inf is caught at every step.
    allow_unstable_dt : bool
        Skip the time-step refusal (only for testing the stability guard).
    progress : bool
        Report progress in :meth:`run`.

    Attributes
    ----------
    external : callable or None
        ``fn(sim) -> (forces (N, 3), torques (N, 3))`` in N and N m, or None; called
        once per step with the state at the start of the step (positions, full-step
        velocities) and applied as a constant force over the step (plug-flow drag
        now, LBM coupling later). Its work enters the energy balance.
    time : float
        Simulated time, s.
    contact_duration, contact_duration_central : float
        Worst-case (rotation included) and central contact durations, s.
    dt, dt_critical : float
        Time step and the stable limit enforced, s.
    stats : dict
        ``steps``, ``particle_steps``, ``node_evals`` (contact-node evaluations),
        ``rebuilds``, ``wall_seconds`` (time spent stepping).
    """

    def __init__(self, shapes, material, container, *, gravity=(0.0, 0.0, -9.81), dt=None,
                 dt_fraction=0.05, worst_fraction=0.1, threads=None, bed_height=None, skin=None, cap_fraction=0.02,
                 check_interval=200, allow_unstable_dt=False, progress=True):
        if isinstance(shapes, _b._Shape):
            shapes = [shapes]
        self.shapes = list(shapes)
        self.material = material
        self.container = container
        self.shape_table = _b.pack_shapes(self.shapes)
        self.progress = progress
        self.threads = threads
        self.external = None
        g = np.asarray(gravity, dtype=float).reshape(3)
        if not np.all(np.isfinite(g)):
            raise ParameterError(f"gravity must be finite (m/s^2), got {gravity}")
        self.gravity = g
        gmag = float(np.linalg.norm(g))
        rho = material.density
        st = self.shape_table
        sizes = st.ssize
        self._shape_mass = rho * st.svol
        self._shape_inertia = rho * st.smom
        dmax = float(sizes.max())
        dmin = float(sizes.min())
        if bed_height is None:
            H = container.height if math.isfinite(container.height) else 20 * dmax
        else:
            H = float(bed_height)
            if not H > 0:
                raise ParameterError(f"bed_height must be positive (m), got {bed_height}")
        self.bed_height = H
        gload = gmag if gmag > 0 else 9.81
        # effective mass for the time step (pairs of the lightest body, rotation included)
        mrot = np.array([rho * s.rotational_mass() for s in self.shapes])
        m_eff = 0.5 * float(np.min(np.minimum(self._shape_mass, mrot)))
        m_cen = 0.5 * float(np.min(self._shape_mass))
        if not (0 < dt_fraction and 0 < worst_fraction <= 0.2):
            raise ParameterError(f"dt_fraction={dt_fraction} and worst_fraction={worst_fraction} must be "
                                 "positive, worst_fraction at most the stable 0.2")
        r_min = float(np.min(st.srad))
        self._law = LAW_LINEAR if material.law == "linear" else LAW_HERTZ
        kn = kt_ratio = Es = Gs = 0.0
        if self._law == LAW_LINEAR:
            kn = material.stiffness if material.stiffness is not None else \
                _b.default_linear_stiffness(rho, dmax, H, gload)
            self.stiffness = float(kn)
            self.youngs_modulus = None
            t_c = math.pi * math.sqrt(m_eff / kn)
            self.contact_duration = t_c
            self.contact_duration_central = math.pi * math.sqrt(m_cen / kn)
            dt_default = min(dt_fraction * self.contact_duration_central, worst_fraction * t_c)
            self.dt_critical = 0.2 * t_c
            kt_ratio = material.tangential_ratio
            self._stiffness_text = f"k_n={kn:.3g} N/m"
        else:
            E = material.youngs_modulus if material.youngs_modulus is not None else \
                _b.default_youngs_modulus(rho, dmax, H, gload, material.poisson)
            self.youngs_modulus = float(E)
            Es, Gs = material.effective_moduli(E)
            v_ref = max(math.sqrt(2 * gmag * H), 0.1)
            R_star = 0.5 * r_min
            t_c = 2.87 * (m_eff**2 / (R_star * Es**2 * v_ref)) ** 0.2
            G = E / (2 * (1 + material.poisson))
            from ..references import rayleigh_time
            t_r = rayleigh_time(r_min, rho, G, material.poisson)
            self.contact_duration = t_c
            self.contact_duration_central = 2.87 * (m_cen**2 / (R_star * Es**2 * v_ref)) ** 0.2
            self.rayleigh_time = t_r
            dt_default = min(dt_fraction * self.contact_duration_central, worst_fraction * t_c, 0.2 * t_r)
            self.dt_critical = min(0.2 * t_c, t_r)
            # tangent stiffness at the design overlap, for reports
            self.stiffness = 2 * Es * math.sqrt(0.25 * dmax * _b.DEFAULT_OVERLAP_FRACTION * dmax)
            self._stiffness_text = f"E={E:.3g} Pa (tangent k_n={self.stiffness:.3g} N/m at 0.4 % overlap)"
        if dt is None:
            dt = dt_default
        dt = float(dt)
        if not dt > 0:
            raise ParameterError(f"dt must be positive (s), got {dt}")
        if dt > self.dt_critical and not allow_unstable_dt:
            raise ParameterError(
                f"dt={dt:.3g} s exceeds the stable limit dt_critical={self.dt_critical:.3g} s "
                f"(0.2 contact durations, {self._stiffness_text}, smallest effective mass {m_eff:.3g} kg); "
                f"use dt <= {self.dt_critical:.3g} s or a softer material")
        self.dt = dt
        mu_wall = material.friction if material.wall_friction is None else material.wall_friction
        self._params = Params(dt=dt, gx=float(g[0]), gy=float(g[1]), gz=float(g[2]), law=int(self._law),
                              kn=float(kn), kt_ratio=float(kt_ratio), e_star=float(Es), g_star=float(Gs),
                              damping=float(damping_for_restitution(material.restitution, material.law)),
                              mu=float(material.friction), mu_wall=float(mu_wall),
                              mu_roll=float(material.rolling_friction), cap=float(cap_fraction))
        self.skin = float(skin) if skin is not None else 0.2 * dmin
        if not self.skin > 0:
            raise ParameterError(f"skin must be positive (m), got {skin}")
        wtype, wp, wn, wr, lo, length, per, nwall = container.arrays()
        check_periodic(length, per, float(st.sbound.max()), self.skin)
        self._wall_geometry = {"kind": wtype, "point": wp, "normal": wn, "radius": wr, "n_walls": int(nwall)}
        self._nwall = nwall
        self._lo, self._length, self._per = lo, length, per
        self._frame = Frame(lo=lo, length=length, periodic=per)
        self.check_interval = int(check_interval)
        self.time = 0.0
        self.stats = {"steps": 0, "particle_steps": 0, "node_evals": 0, "rebuilds": 0, "wall_seconds": 0.0}
        self._alloc(0)
        self._need_rebuild = True
        self._skip_first = False
        self._reset_energy_baseline()

    # ------------------------------------------------------------------ state
    def _alloc(self, N):
        self._x = np.zeros((N, 3))
        self._v = np.zeros((N, 3))
        self._Lb = np.zeros((N, 3))
        self._q = np.zeros((N, 4))
        self._q[:, 0] = 1.0
        self._w = np.zeros((N, 3))
        self._F = np.zeros((N, 3))
        self._T = np.zeros((N, 3))
        self._mass = np.zeros(N)
        self._inertia = np.ones((N, 3))
        self._iso = np.zeros(N, np.bool_)
        self._sid = np.zeros(N, np.int64)
        self._xref = np.zeros((N, 3))
        self._nev = np.zeros(N, np.int64)
        self._asleep = np.zeros(N, np.bool_)
        W = self._nwall
        self._whist = np.zeros((N * W, HIST))
        self._wflag = np.zeros(N * W, np.int8)
        self._wdelta = np.zeros(N * W)
        self._wE = np.zeros(N * W)
        self._start = np.zeros(N + 1, np.int64)
        self._pj = np.zeros(0, np.int64)
        self._tstart = np.zeros(N + 1, np.int64)
        self._tpair = np.zeros(0, np.int64)
        self._hist = np.zeros((0, HIST))
        self._flag = np.zeros(0, np.int8)
        self._pF = np.zeros((0, 3))
        self._pTi = np.zeros((0, 3))
        self._pTj = np.zeros((0, 3))
        self._pdelta = np.zeros(0)
        self._pE = np.zeros(0)
        self._alloc_node_lists(0)

    def _alloc_node_lists(self, P):
        """Empty node lists of the narrow phase (``Pairs.nc_*``) for the P pairs of the
        present list: NODE_LIST_CAPACITY slots per direction of a pair of two node-based
        bodies (cylinders, level sets), none for a pair with a sphere."""
        cap = np.zeros(2 * P, np.int64)
        if P:
            st = self.shape_table.stype
            i = np.repeat(np.arange(self.n), np.diff(self._start))
            both = (st[self._sid[i]] > 0) & (st[self._sid[self._pj]] > 0)
            cap[0::2] = cap[1::2] = np.where(both, NODE_LIST_CAPACITY, 0)
        self._nc_off = np.zeros(2 * P + 1, np.int64)
        np.cumsum(cap, out=self._nc_off[1:])
        self._nc_n = np.full(2 * P, -1, np.int32)
        self._nc_ref = np.zeros((2 * P, 13))
        self._nc_idx = np.zeros(int(self._nc_off[-1]), np.int32)

    @property
    def n(self):
        """Number of bodies."""
        return self._x.shape[0]

    def add(self, shape_ids, positions, quaternions=None, velocities=None, omegas=None):
        """Add bodies.

        Parameters
        ----------
        shape_ids : int or (n,) ints
            Indices into ``shapes``.
        positions : (n, 3)
            Centroids (x, y, z), m.
        quaternions : (n, 4), optional
            Orientations (w, x, y, z), body to lab (normalised here); default identity.
        velocities : (n, 3), optional, m/s
        omegas : (n, 3), optional
            Angular velocities in the lab frame, rad/s.

        Returns
        -------
        ndarray of int
            Indices of the new bodies.
        """
        pos = np.atleast_2d(np.asarray(positions, dtype=float))
        n = pos.shape[0]
        if pos.shape != (n, 3) or not np.all(np.isfinite(pos)):
            raise ParameterError(f"positions must be a finite (n, 3) array in m, got shape {pos.shape}")
        sid = np.broadcast_to(np.asarray(shape_ids, dtype=np.int64), (n,)).copy()
        if np.any(sid < 0) or np.any(sid >= len(self.shapes)):
            raise ParameterError(f"shape_ids must be in 0..{len(self.shapes) - 1}")
        q = np.tile([1.0, 0, 0, 0], (n, 1)) if quaternions is None else \
            np.array(np.broadcast_to(np.asarray(quaternions, dtype=float), (n, 4)))
        qn = np.linalg.norm(q, axis=1)
        if np.any(~np.isfinite(qn)) or np.any(qn < 1e-12):
            raise ParameterError("quaternions must be non-zero finite (w, x, y, z)")
        q = q / qn[:, None]
        vel = np.zeros((n, 3)) if velocities is None else \
            np.array(np.broadcast_to(np.asarray(velocities, float), (n, 3)))
        om = np.zeros((n, 3)) if omegas is None else np.array(np.broadcast_to(np.asarray(omegas, float), (n, 3)))
        for a in range(3):
            if self._per[a]:
                pos[:, a] = self._lo[a] + np.mod(pos[:, a] - self._lo[a], self._length[a])
        N0 = self.n
        old = {k: getattr(self, k) for k in ("_x", "_v", "_Lb", "_q", "_w", "_F", "_T", "_mass", "_inertia",
                                              "_iso", "_sid", "_xref", "_nev", "_asleep", "_whist", "_wflag", "_wdelta",
                                              "_wE")}
        pairs = self._pairs()
        self._alloc(N0 + n)
        for k, arr in old.items():
            getattr(self, k)[: len(arr)] = arr
        self._start_old = pairs
        s = slice(N0, N0 + n)
        self._x[s] = pos
        self._v[s] = vel
        self._q[s] = q
        self._sid[s] = sid
        self._mass[s] = self._shape_mass[sid]
        I = self._shape_inertia[sid]
        self._inertia[s] = I
        self._iso[s] = (np.ptp(I, axis=1) <= 1e-12 * I.max(axis=1))
        R = quat_to_matrix(q, normalise=False)
        self._Lb[s] = I * np.einsum("nji,nj->ni", R, om)
        self._w[s] = om
        self._need_rebuild = True
        self._skip_first = False
        self._forces_valid = False
        self._reset_energy_baseline()
        return np.arange(N0, N0 + n)

    # accessors (views: modify through the setters)
    @property
    def positions(self):
        """Centroids (N, 3), m."""
        return self._x

    @positions.setter
    def positions(self, value):
        self._x[:] = value
        self._need_rebuild = True
        self._forces_valid = False
        self._reset_energy_baseline()

    @property
    def quaternions(self):
        """Orientations (N, 4), (w, x, y, z), body to lab."""
        return self._q

    @quaternions.setter
    def quaternions(self, value):
        q = np.asarray(value, float)
        q = q / np.linalg.norm(q, axis=1, keepdims=True)
        w = self._w.copy()
        self._q[:] = q
        self.omegas = w

    @property
    def velocities(self):
        """Velocities (N, 3), m/s."""
        return self._v

    @velocities.setter
    def velocities(self, value):
        self._v[:] = value
        self._reset_energy_baseline()
        if getattr(self, "_forces_valid", False):
            self._take_baseline()

    @property
    def omegas(self):
        """Angular velocities (N, 3) in the lab frame, rad/s."""
        return self._w

    @omegas.setter
    def omegas(self, value):
        om = np.array(np.broadcast_to(np.asarray(value, float), (self.n, 3)))
        R = quat_to_matrix(self._q, normalise=False)
        self._Lb[:] = self._inertia * np.einsum("nji,nj->ni", R, om)
        self._w[:] = om
        self._reset_energy_baseline()
        if getattr(self, "_forces_valid", False):
            self._take_baseline()

    @property
    def shape_ids(self):
        """Shape index of each body (N,)."""
        return self._sid

    @property
    def asleep(self):
        """Bodies held fixed (bool (N,), read-only copy; set with :meth:`set_asleep`)."""
        return self._asleep.copy()

    def set_asleep(self, mask):
        """Hold bodies fixed ("asleep") or release them (:mod:`lbdem.dem.sleep`).

        An asleep body is not moved and its velocity and angular velocity are zero; the
        forces between two asleep bodies and on an asleep body from the walls are not
        evaluated (their contact history is kept); an awake body in contact with an
        asleep one feels the full contact force, as from a fixed body.  Changing the set
        restarts the energy balance of the stability check.

        Parameters
        ----------
        mask : (N,) bool
        """
        m = np.asarray(mask, bool).reshape(-1)
        if m.shape != (self.n,):
            raise ParameterError(f"asleep mask must have {self.n} entries, got {m.shape}")
        if np.array_equal(m, self._asleep):
            return
        self._asleep[:] = m
        self._v[m] = 0.0
        self._w[m] = 0.0
        self._Lb[m] = 0.0
        self._forces_valid = False
        self._reset_energy_baseline()

    @property
    def masses(self):
        """Masses (N,), kg."""
        return self._mass

    @property
    def forces(self):
        """Total force on each body at the last step (N, 3), N."""
        return self._F

    @property
    def torques(self):
        """Total torque on each body at the last step (N, 3), N m (lab)."""
        return self._T

    def angular_momentum(self):
        """Total angular momentum about the origin, lab frame, kg m^2/s."""
        R = quat_to_matrix(self._q, normalise=False)
        L = np.einsum("nij,nj->ni", R, self._Lb)
        return L.sum(axis=0) + np.cross(self._x, self._mass[:, None] * self._v).sum(axis=0)

    def kinetic_energy(self):
        """Translational plus rotational kinetic energy, J."""
        if self.n == 0:
            return 0.0
        return float(0.5 * np.sum(self._mass * np.sum(self._v**2, axis=1))
                     + 0.5 * np.sum(self._Lb**2 / self._inertia))

    def elastic_energy(self):
        """Energy stored in the contact springs, J."""
        return float(self._pE.sum() + self._wE.sum())

    def max_speed(self):
        """Largest body speed, m/s."""
        return float(np.sqrt(np.max(np.sum(self._v**2, axis=1)))) if self.n else 0.0

    def max_overlap(self):
        """Largest contact overlap, m."""
        a = self._pdelta.max() if self._pdelta.size else 0.0
        b = self._wdelta.max() if self._wdelta.size else 0.0
        return float(max(a, b, 0.0))

    def max_overlap_ratio(self):
        """Largest overlap divided by the smaller size of the two bodies in contact."""
        size = self.shape_table.ssize[self._sid]
        r = 0.0
        if self._pdelta.size:
            i = np.repeat(np.arange(self.n), np.diff(self._start))
            d = self._pdelta / np.minimum(size[i], size[self._pj])
            r = d.max()
        if self._wdelta.size:
            r = max(r, (self._wdelta.reshape(self.n, -1) / size[:, None]).max())
        return float(r)

    @property
    def contact_count(self):
        """Number of body-body and body-wall contacts."""
        return int(np.count_nonzero(self._pdelta > 0) + np.count_nonzero(self._wdelta > 0))

    def contacts(self):
        """Body-body contacts at the last step.

        Returns
        -------
        dict with ``i``, ``j`` (indices), ``overlap`` (m) and ``force`` (N, on i).
        """
        i = np.repeat(np.arange(self.n), np.diff(self._start))
        on = self._pdelta > 0
        return {"i": i[on], "j": self._pj[on], "overlap": self._pdelta[on], "force": self._pF[on]}

    def coordination(self):
        """Body-body contacts per body (N,)."""
        c = self.contacts()
        return np.bincount(c["i"], minlength=self.n) + np.bincount(c["j"], minlength=self.n)

    # ------------------------------------------------------------------ stepping
    def _bodies(self, Fext, Text):
        """The body state as a :class:`~lbdem.dem.records.Bodies` record (views)."""
        return Bodies(pos=self._x, vel=self._v, ang_mom_b=self._Lb, quat=self._q, omega=self._w, force=self._F,
                      torque=self._T, mass=self._mass, inertia=self._inertia, iso=self._iso, sid=self._sid,
                      pos_ref=self._xref, node_evals=self._nev, f_ext=Fext, t_ext=Text, asleep=self._asleep)

    def _pairs(self):
        """The pair list and its contact state as a :class:`~lbdem.dem.records.Pairs` record."""
        return Pairs(start=self._start, pj=self._pj, tstart=self._tstart, tpair=self._tpair, hist=self._hist,
                     flag=self._flag, force=self._pF, torque_i=self._pTi, torque_j=self._pTj,
                     overlap=self._pdelta, energy=self._pE, nc_off=self._nc_off, nc_n=self._nc_n,
                     nc_ref=self._nc_ref, nc_idx=self._nc_idx)

    def _walls(self):
        """The walls and the body-wall contact state as a :class:`~lbdem.dem.records.Walls` record."""
        return Walls(hist=self._whist, flag=self._wflag, overlap=self._wdelta, energy=self._wE,
                     **self._wall_geometry)

    def _rebuild(self):
        N = self.n
        old = getattr(self, "_start_old", None)
        if old is None:
            old = self._pairs()
        self._start_old = None
        if N and not np.ptp(self._x, axis=0).max() < 1e5 * float(self.shape_table.ssize.max()):
            i = int(np.argmax(np.abs(self._x - np.median(self._x, axis=0)).max(axis=1)))  # flown farthest
            raise StabilityError(  # before the neighbour grid of an exploded state overflows
                f"DEM bodies flew apart within {self.check_interval} steps after t={self.time:.4g} s: body "
                f"{i} is {np.abs(self._x[i]).max():.3g} m out; likely cause: {self._likely_cause(i)}")
        start, pj = build_pairs(self._x, self.shape_table.sbound[self._sid], self.skin,
                                self._lo, self._length, self._per)
        P = pj.shape[0]
        self._start, self._pj = start, pj
        self._hist = np.zeros((P, HIST))
        self._flag = np.zeros(P, np.int8)
        self._tstart, self._tpair = transpose(N, start, pj)
        self._pF = np.zeros((P, 3))
        self._pTi = np.zeros((P, 3))
        self._pTj = np.zeros((P, 3))
        self._pdelta = np.zeros(P)
        self._pE = np.zeros(P)
        self._alloc_node_lists(P)
        if old.pj.shape[0] and P:
            carry_history(N, old, self._pairs())
        self._xref = self._x.copy()
        self._need_rebuild = False
        self.stats["rebuilds"] += 1

    def _advance(self, nsteps, Fext, Text):
        """nsteps steps with constant external forces; returns work done by gravity+external."""
        work = 0.0
        left = nsteps
        h2 = (0.5 * self.skin) ** 2
        while left > 0:
            if self._need_rebuild:
                self._rebuild()
                if not getattr(self, "_forces_valid", False):
                    # forces at the current state, without moving (first step after add)
                    self._compute_forces(Fext, Text)
            done, need, wk, nbad = advance(left, self._skip_first, h2, self._bodies(Fext, Text), self._pairs(),
                                           self._walls(), self._frame, self._params, self.shape_table)
            work += wk
            left -= done
            if nbad:
                self.check_finite(step=self.stats["steps"] + nsteps - left)
            if need:
                self._need_rebuild = True
                self._skip_first = True
                self._forces_valid = True
            else:
                self._skip_first = False
        return work

    def _compute_forces(self, Fext, Text):
        """Evaluate forces at the present state (no motion): a zero-length step."""
        params = self._params._replace(dt=0.0)
        bodies = self._bodies(Fext, Text)
        pairs = self._pairs()
        pair_forces(bodies, pairs, self._frame, params, self.shape_table)
        if second_half(bodies, pairs, self._walls(), params, self.shape_table):
            self.check_finite(step=self.stats["steps"])
        self._forces_valid = True
        if self._baseline_pending:
            self._take_baseline()

    def compute_forces(self):
        """Evaluate contact, wall, gravity and external forces at the present state
        without moving anything (results in :attr:`forces`, :attr:`torques`; contact
        overlaps in :meth:`contacts`)."""
        if self.n == 0:
            return
        if self._need_rebuild:
            self._rebuild()
        Fext, Text = self._external()
        self._compute_forces(Fext, Text)
        self._skip_first = False

    def _external(self):
        N = self.n
        if self.external is None:
            return np.zeros((N, 3)), np.zeros((N, 3))
        out = self.external(self)
        if out is None:
            return np.zeros((N, 3)), np.zeros((N, 3))
        F, T = out
        F = np.ascontiguousarray(np.broadcast_to(np.asarray(F, float), (N, 3)))
        T = np.zeros((N, 3)) if T is None else np.ascontiguousarray(np.broadcast_to(np.asarray(T, float), (N, 3)))
        if not (np.isfinite(F).all() and np.isfinite(T).all()):
            bad = ~(np.isfinite(F).all(axis=1) & np.isfinite(T).all(axis=1))
            i = int(np.argmax(bad))
            name = getattr(self.external, "__qualname__", type(self.external).__name__)
            raise StabilityError(
                f"DEM external force/torque became NaN/Inf at step {self.stats['steps'] + 1} (t={self.time:.4g} s): "
                f"body {i} ({int(bad.sum())} of {N} bodies); likely cause: the external force model {name} "
                "(plug-flow drag or fluid coupling); check its input (fluid state, voidage)")
        return F, T

    def _set_threads(self):
        """Set numba's thread count for this simulation; returns the previous count."""
        import numba
        old = numba.get_num_threads()
        if self.threads is not None:
            numba.set_num_threads(max(1, min(int(self.threads), numba.config.NUMBA_NUM_THREADS)))
        elif oversubscribed():
            numba.set_num_threads(1)
        return old

    def step(self, n=1):
        """Advance ``n`` time steps."""
        n = int(n)
        if self.n == 0 or n <= 0:
            self.time += max(n, 0) * self.dt
            return
        old_threads = self._set_threads()
        try:
            self._step(n)
        finally:
            import numba
            numba.set_num_threads(old_threads)

    def _step(self, n):
        t0 = _time.perf_counter()
        left = n
        while left > 0:
            if self.external is not None:
                chunk = 1
            else:
                chunk = min(left, self.check_interval - self._since_check)
            Fext, Text = self._external()
            wk = self._advance(chunk, Fext, Text)
            self._work += wk
            left -= chunk
            self.time += chunk * self.dt
            self.stats["steps"] += chunk
            self.stats["particle_steps"] += chunk * self.n
            self._since_check += chunk
            if self._since_check >= self.check_interval:
                self._since_check = 0
                self.check_stability()
        self.stats["node_evals"] = int(self._nev.sum())
        self.stats["wall_seconds"] += _time.perf_counter() - t0

    def _reset_energy_baseline(self):
        # the baseline is taken once the forces (and elastic energies) of the new state
        # have been evaluated, see _compute_forces
        self._work = 0.0
        self._since_check = 0
        self._baseline_pending = True
        self._E0 = 0.0
        self._Escale = 0.0
        self._last_excess = 0.0  # energy excess / tolerance at the last check
        self._insert_overlap = 0.0  # largest overlap ratio at the baseline (insertion)

    def _take_baseline(self):
        e = self.kinetic_energy() + self.elastic_energy()
        self._insert_overlap = self.max_overlap_ratio()
        self._last_excess = 0.0
        self._work = 0.0
        self._E0 = e
        self._Escale = e
        self._baseline_pending = False

    def check_finite(self, step=None):
        """Raise StabilityError if any body's state or force is NaN/Inf.

        The message (one line) names the step, the first such body, what is
        non-finite and the likely cause.  The integrator calls this at the step where
        a non-finite value first appears; it costs O(N).

        Parameters
        ----------
        step : int, optional
            Step number to report (default: the steps done so far).
        """
        if self.n == 0:
            return
        fields = (("position", self._x), ("velocity", self._v), ("angular momentum", self._Lb),
                  ("orientation", self._q), ("angular velocity", self._w), ("force", self._F),
                  ("torque", self._T))
        bad = {name: ~np.isfinite(a).all(axis=1) for name, a in fields}
        anyb = np.logical_or.reduce(list(bad.values()))
        if not anyb.any():
            return
        i = int(np.argmax(anyb))
        what = ", ".join(name for name, b in bad.items() if b[i])
        step = self.stats["steps"] if step is None else int(step)
        t = self.time + max(step - self.stats["steps"], 0) * self.dt
        shape = type(self.shapes[int(self._sid[i])]).__name__
        raise StabilityError(
            f"DEM state became NaN/Inf at step {step} (t={t:.4g} s): body {i} ({shape} {int(self._sid[i])}; "
            f"{int(anyb.sum())} of {self.n} bodies non-finite) has a non-finite {what}; likely cause: "
            f"{self._likely_cause(i)}")

    def _likely_cause(self, i):
        """Most likely reason of a blow-up at body ``i`` (for the error line)."""
        limit = f"dt_critical={self.dt_critical:.3g} s"
        if self.dt > self.dt_critical:
            return (f"time step too large for the stiffness: dt={self.dt:.3g} s is "
                    f"{self.dt / self.dt_critical:.3g} x the stable limit {limit} ({self._stiffness_text}); "
                    f"use dt <= {self.dt_critical:.3g} s or a softer material")
        W = self._nwall
        rows = np.concatenate([np.arange(self._start[i], self._start[i + 1]),
                               self._tpair[self._tstart[i]:self._tstart[i + 1]]]) if self._pj.size else []
        initial = bool(np.any(self._flag[rows] == 2)) if len(rows) else False
        initial |= bool(np.any(self._wflag[i * W:(i + 1) * W] == 2)) if W else False
        if initial or self._insert_overlap > self._params.cap:
            return (f"bodies inserted overlapping (body {i} is in an initial-overlap contact; largest overlap at "
                    f"insertion {self._insert_overlap:.2g} of the smaller size): insert with "
                    f"clearance, or reduce dt (dt={self.dt:.3g} s, {limit})")
        if self._last_excess > 0.5:
            return (f"energy was growing at the last check (time step too large for the stiffness): "
                    f"reduce dt (dt={self.dt:.3g} s, {limit}) or the stiffness ({self._stiffness_text})")
        return (f"time step too large for the stiffness or the shapes (dt={self.dt:.3g} s, {limit}, "
                f"{self._stiffness_text}), or bodies inserted overlapping; reduce dt")

    def check_stability(self):
        """Raise StabilityError on NaN/Inf or on energy growth beyond the work put in."""
        self.check_finite()
        if self._baseline_pending:
            self._take_baseline()
            return
        E = self.kinetic_energy() + self.elastic_energy()
        self._Escale = max(self._Escale, E, abs(self._work))
        excess = E - self._work - self._E0
        # tolerance: 5 % of the largest energy seen since the baseline, plus the energy of
        # lifting every body by 5 % of its size (growth from an instability is exponential)
        gmag = float(np.linalg.norm(self.gravity))
        floor = 0.05 * gmag * float(np.sum(self._mass * self.shape_table.ssize[self._sid]))
        self._last_excess = excess / (0.05 * self._Escale + floor) if floor > 0 or self._Escale > 0 else 0.0
        if excess > 0.05 * self._Escale + floor and excess > 0:
            raise StabilityError(
                f"DEM energy grew by {excess:.3g} J without input (t={self.time:.4g} s, dt={self.dt:.3g} s, "
                f"{self._stiffness_text}); reduce dt (dt_critical={self.dt_critical:.3g} s) or the stiffness")

    def run(self, t_end=None, *, until_rest=True, ke_per_particle=None, v_max=None, max_time=None,
            max_wall_time=None, rest_window=None, callback=None, callback_interval=None, progress=None):
        """Run until rest, a time, or a limit.

        Parameters
        ----------
        t_end : float, optional
            Simulated time to stop at, s.
        until_rest : bool
            Stop as soon as the bodies are at rest: mean kinetic energy per body below
            ``ke_per_particle`` AND largest speed below ``v_max``, both holding over
            ``rest_window`` of simulated time (checked every ``check_interval`` steps).
        ke_per_particle : float, optional
            J; default ``0.5 m_mean (v_max / 3)^2``.
        v_max : float, optional
            m/s; default ``0.01 sqrt(|g| d_min)`` (1 % of the free-fall speed over one
            smallest grain size; 1 mm/s for 1 mm grains), or 1e-4 m/s without gravity.
        max_time : float, optional
            Largest simulated duration of this call, s (default 10 s if neither
            ``t_end`` nor ``max_time`` is given).
        max_wall_time : float, optional
            Wall-clock limit, s.
        rest_window : float, optional
            s; default ``2 sqrt(d_min / |g|)``.
        callback : callable, optional
            ``callback(sim)`` every ``callback_interval`` s of simulated time; a True
            return stops the run (reason ``"callback"``).
        callback_interval : float, optional
            s (default: every check).
        progress : bool, optional
            Override the simulation's ``progress`` setting.

        Returns
        -------
        dict
            ``time`` (s), ``steps``, ``reason`` ("rest", "t_end", "max_time",
            "max_wall_time", "callback"), ``kinetic_energy`` (J), ``max_speed``
            (m/s), ``max_overlap`` (m), ``max_overlap_ratio``, ``contacts``,
            ``wall_seconds``.
        """
        gmag = float(np.linalg.norm(self.gravity))
        dmin = float(np.min(self.shape_table.ssize))
        if v_max is None:
            v_max = 0.01 * math.sqrt(gmag * dmin) if gmag > 0 else 1e-4
        if ke_per_particle is None:
            m_mean = float(self._mass.mean()) if self.n else 0.0
            ke_per_particle = 0.5 * m_mean * (v_max / 3) ** 2
        if rest_window is None:
            rest_window = 2 * math.sqrt(dmin / gmag) if gmag > 0 else 100 * self.contact_duration
        t_start = self.time
        if max_time is None and t_end is None:
            max_time = 10.0
        t_stop = math.inf
        if t_end is not None:
            t_stop = min(t_stop, float(t_end))
        if max_time is not None:
            t_stop = min(t_stop, t_start + float(max_time))
        show = self.progress if progress is None else progress
        prog = Progress("DEM", enabled=show)
        w0 = _time.perf_counter()
        steps0 = self.stats["steps"]
        rest_since = None
        next_cb = self.time + (callback_interval or 0.0)
        reason = None
        while True:
            n_left = int(math.ceil((t_stop - self.time) / self.dt - 1e-9)) if math.isfinite(t_stop) \
                else self.check_interval
            if n_left <= 0:
                reason = "t_end" if (t_end is not None and t_stop >= float(t_end) - 0.5 * self.dt) else "max_time"
                break
            self.step(min(n_left, self.check_interval))
            ke = self.kinetic_energy()
            vm = self.max_speed()
            if until_rest and self.n:
                if ke / self.n < ke_per_particle and vm < v_max:
                    if rest_since is None:
                        rest_since = self.time
                    if self.time - rest_since >= rest_window:
                        reason = "rest"
                        break
                else:
                    rest_since = None
            if callback is not None and self.time >= next_cb:
                next_cb = self.time + (callback_interval or 0.0)
                if callback(self):
                    reason = "callback"
                    break
            if max_wall_time is not None and _time.perf_counter() - w0 > max_wall_time:
                reason = "max_wall_time"
                break
            prog.update(self.stats["steps"] - steps0, time=f"{self.time:.4g} s", ke=ke, v_max=vm)
        wall = _time.perf_counter() - w0
        prog.close(f"{reason} at t={self.time:.4g} s after {self.stats['steps'] - steps0} steps, {wall:.1f} s")
        return {"time": self.time, "steps": self.stats["steps"] - steps0, "reason": reason,
                "kinetic_energy": self.kinetic_energy(), "max_speed": self.max_speed(),
                "max_overlap": self.max_overlap(), "max_overlap_ratio": self.max_overlap_ratio(),
                "contacts": self.contact_count, "wall_seconds": wall}

    def __repr__(self):
        return (f"Simulation({self.n} bodies, {len(self.shapes)} shapes, {self.material.law}, "
                f"{self._stiffness_text}, dt={self.dt:.3g} s, {self.container!r})")

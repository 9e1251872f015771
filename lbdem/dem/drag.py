"""Fluid forces of the ``plug`` scene: a uniform upward Stokes plug flow, no lattice.

The fluid is not solved: it moves straight up with a prescribed superficial
(Darcy) velocity ``U`` through the whole container, so its interstitial velocity at
a grain is ``u_f = U / eps`` with ``eps`` the local voidage.  Each grain feels

buoyancy
    ``F_b = -rho_f V g`` (hydrostatic pressure of the fluid, ``g = (0, 0, -9.81)``).
drag (``voidage="di_felice"``, default)
    ``F_d = 3 pi mu d (u_f - v) f_SN(Re) eps^(-chi(Re))`` with the Schiller-Naumann
    correction ``f_SN = 1 + 0.15 Re^0.687``, the superficial slip Reynolds number
    ``Re = rho_f d eps |u_f - v| / mu`` and Di Felice's (1994) exponent
    ``chi = 3.7 - 0.65 exp(-(1.5 - log10 Re)^2 / 2)``.  This is Di Felice's drag
    divided by ``eps`` ("model B" of Zhou et al. 2010): with no resolved pressure
    field the ``1/eps`` carries the dynamic pressure gradient, so that a grain at rest
    in a uniform bed balances its buoyant weight when ``U = U_t eps^(chi + 1)``, i.e.
    Richardson-Zaki with ``n = chi + 1`` (4.70 in the Stokes limit against their
    4.65).
drag (``voidage="richardson_zaki"``)
    ``F_d = 3 pi mu d eps (u_f - v) f_SN(Re) eps^(-n)`` with ``n`` from
    :func:`lbdem.references.richardson_zaki_n` at the grain's single-particle
    terminal Reynolds number: Richardson-Zaki by construction in the Stokes limit.
rotational drag
    ``T = -8 pi mu r^3 omega`` (Stokes, ``r = d/2``; no voidage correction; the
    plug flow has no vorticity).

``d`` is the volume-equivalent diameter of the grain (exact for spheres; for
cylinders and library grains the drag of the equivalent sphere, no shape factor).

Local voidage
    Grain volumes are spread onto a coarse lattice of nodes (spacing ``cell`` >= 3
    grain diameters by default) with trilinear cloud-in-cell weights; each node's
    control volume ``cell^3`` is cut to the container (sampled once); the node
    voidage ``1 - solid / inside volume`` is interpolated back to the grains with the
    same weights and clipped to ``[eps_min, 1]``.  Periodic directions wrap.

Minimum fluidisation
    :func:`check_fluidisation` computes ``u_mf`` with Wen & Yu's Ergun constants
    (:func:`lbdem.references.u_mf`) for the smallest grains and warns
    (:class:`FluidisationWarning`) when ``U >= u_mf``: the bed would lift, and a
    plug flow is no longer a model of it.

Nothing here allocates a lattice: memory is O(number of grains) plus the coarse
voidage nodes.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from numba import njit

from ..errors import ParameterError

__all__ = [
    "FluidisationWarning",
    "PlugFlow",
    "VoidageGrid",
    "check_fluidisation",
    "di_felice_chi",
    "plug_forces",
    "terminal_velocity",
]


class FluidisationWarning(UserWarning):
    """A plug flow at or above minimum fluidisation."""


# ---------------------------------------------------------------------------
# single-particle closure
# ---------------------------------------------------------------------------


def di_felice_chi(Re):
    """Di Felice (1994) voidage exponent ``chi = 3.7 - 0.65 exp(-(1.5 - log10 Re)^2 / 2)``.

    Parameters
    ----------
    Re : float or array
        Particle Reynolds number on the superficial slip velocity.

    Examples
    --------
    >>> round(di_felice_chi(1e-4), 3)
    3.7
    """
    Re = np.maximum(np.asarray(Re, dtype=float), 1e-12)
    chi = 3.7 - 0.65 * np.exp(-0.5 * (1.5 - np.log10(Re)) ** 2)
    return chi if chi.ndim else float(chi)


def terminal_velocity(rho_p, rho_f, mu, d, g=9.81):
    """Single-sphere terminal velocity with the Schiller-Naumann drag (m/s).

    Solves ``3 pi mu d U (1 + 0.15 Re^0.687) = (rho_p - rho_f) g pi d^3 / 6`` with
    ``Re = rho_f U d / mu``; equals :func:`lbdem.references.stokes_settling_velocity`
    for ``Re -> 0``.

    Parameters
    ----------
    rho_p, rho_f : float
        Grain and fluid density, kg/m^3.
    mu : float
        Dynamic viscosity, Pa s.
    d : float
        Diameter, m.
    g : float
        Gravity, m/s^2.

    Returns
    -------
    float
        Terminal velocity (positive: downward for rho_p > rho_f), m/s.
    """
    from scipy.optimize import brentq

    from ..references import stokes_settling_velocity

    ws = stokes_settling_velocity(rho_p, rho_f, mu, d, g)
    if ws == 0.0:
        return 0.0
    sign = math.copysign(1.0, ws)
    ws = abs(ws)

    def f(U):
        Re = rho_f * U * d / mu
        return U * (1.0 + 0.15 * Re**0.687) - ws

    return sign * brentq(f, 0.0, ws, xtol=1e-14 * ws + 1e-300, rtol=1e-12)


def check_fluidisation(U, rho_f, rho_p, mu, d, g=9.81, warn=True):
    """Minimum fluidisation velocity (Wen & Yu) and a warning at or above it.

    Parameters
    ----------
    U : float
        Superficial upward velocity of the plug flow, m/s.
    rho_f, rho_p : float
        Fluid and grain density, kg/m^3.
    mu : float
        Viscosity, Pa s.
    d : float or array
        Grain (volume-equivalent) diameters, m; the smallest decides.
    g : float
        Gravity, m/s^2.
    warn : bool
        Emit :class:`FluidisationWarning` when ``U >= u_mf``.

    Returns
    -------
    float
        ``u_mf`` of the smallest grains, m/s.
    """
    from ..references import u_mf

    dmin = float(np.min(d))
    umf = u_mf(rho_f, rho_p, mu, dmin, g)
    if warn and U >= umf:
        warnings.warn(
            f"plug flow superficial velocity {U:.4g} m/s is at or above minimum fluidisation "
            f"u_mf = {umf:.4g} m/s (Wen & Yu, d = {dmin:.4g} m): the bed would fluidise; "
            "lower superficial_velocity (e.g. 0.5 u_mf)",
            FluidisationWarning,
            stacklevel=2,
        )
    return umf


# ---------------------------------------------------------------------------
# local voidage on a coarse node lattice
# ---------------------------------------------------------------------------


@njit(cache=True)
def _cic(p, lo, h, n, periodic, idx, w):
    """Trilinear weights of point p on nodes lo + i h; fills idx (8,3) and w (8,)."""
    base = np.empty(3, np.int64)
    frac = np.empty(3)
    for a in range(3):
        s = (p[a] - lo[a]) / h[a]
        if periodic[a]:
            b = int(math.floor(s))
            frac[a] = s - b
            base[a] = b
        else:
            s = min(max(s, 0.0), n[a] - 1.0)
            b = min(int(math.floor(s)), n[a] - 2) if n[a] > 1 else 0
            frac[a] = s - b if n[a] > 1 else 0.0
            base[a] = b
    k = 0
    for i in range(2):
        for j in range(2):
            for m in range(2):
                o = (i, j, m)
                ww = 1.0
                for a in range(3):
                    c = base[a] + o[a]
                    if periodic[a]:
                        c = c % n[a]
                    elif c > n[a] - 1:
                        c = n[a] - 1
                    idx[k, a] = c
                    ww *= frac[a] if o[a] == 1 else 1.0 - frac[a]
                w[k] = ww
                k += 1


@njit(cache=True)
def _deposit(pos, vol, lo, h, n, periodic):
    solid = np.zeros((n[0], n[1], n[2]))
    idx = np.empty((8, 3), np.int64)
    w = np.empty(8)
    for p in range(pos.shape[0]):
        _cic(pos[p], lo, h, n, periodic, idx, w)
        for k in range(8):
            solid[idx[k, 0], idx[k, 1], idx[k, 2]] += w[k] * vol[p]
    return solid


@njit(cache=True)
def _gather(pos, node_eps, lo, h, n, periodic):
    out = np.empty(pos.shape[0])
    idx = np.empty((8, 3), np.int64)
    w = np.empty(8)
    for p in range(pos.shape[0]):
        _cic(pos[p], lo, h, n, periodic, idx, w)
        e = 0.0
        for k in range(8):
            e += w[k] * node_eps[idx[k, 0], idx[k, 1], idx[k, 2]]
        out[p] = e
    return out


class VoidageGrid:
    """Local voidage from grain centroids and volumes on a coarse node lattice.

    Parameters
    ----------
    lo, hi : (3,) array_like
        Bounding box of the container (x, y, z), m.
    cell : float
        Node spacing, m (about 3-5 grain diameters; the box is divided into
        ``ceil(L / cell)`` intervals per axis).
    periodic : (3,) bool
        Periodic axes (x, y, z).
    inside : callable, optional
        ``inside(points (M, 3)) -> bool (M,)``: True inside the container; cuts each
        node's control volume (default: the box).
    eps_min : float
        Lower clip of the estimate.
    """

    def __init__(self, lo, hi, cell, periodic=(False, False, False), inside=None, eps_min=0.2):
        lo = np.asarray(lo, float)
        hi = np.asarray(hi, float)
        if not np.all(hi > lo):
            raise ParameterError(f"voidage grid: hi {tuple(hi)} must exceed lo {tuple(lo)} (m)")
        if not cell > 0:
            raise ParameterError(f"voidage cell must be positive (m), got {cell}")
        self.periodic = np.array(periodic, dtype=np.bool_)
        L = hi - lo
        nint = np.maximum(1, np.ceil(L / cell - 1e-9)).astype(np.int64)
        self.h = L / nint
        # periodic: nint nodes (wrap); bounded: nint + 1 nodes on the faces
        self.n = np.where(self.periodic, nint, nint + 1).astype(np.int64)
        self.lo = lo
        self.eps_min = float(eps_min)
        # inside volume of each node's control volume (cube of side h, clipped to the box)
        m = 6
        sub = (np.arange(m) + 0.5) / m - 0.5
        frac = np.empty(tuple(self.n))
        grids = np.meshgrid(*[np.arange(k) for k in self.n], indexing="ij")
        nodes = np.stack([lo[a] + grids[a] * self.h[a] for a in range(3)], -1).reshape(-1, 3)
        off = np.stack(np.meshgrid(sub, sub, sub, indexing="ij"), -1).reshape(-1, 3) * self.h
        pts = nodes[:, None, :] + off[None, :, :]
        ok = np.ones(pts.shape[:2], bool)
        for a in range(3):
            if not self.periodic[a]:
                ok &= (pts[..., a] >= lo[a]) & (pts[..., a] <= hi[a])
        if inside is not None:
            ok &= np.asarray(inside(pts.reshape(-1, 3)), bool).reshape(ok.shape)
        frac = ok.mean(axis=1).reshape(tuple(self.n))
        self.inside_volume = frac * float(np.prod(self.h))

    def __call__(self, positions, volumes):
        """Voidage at each grain, shape (N,)."""
        pos = np.ascontiguousarray(positions, dtype=float)
        vol = np.ascontiguousarray(volumes, dtype=float)
        if pos.shape[0] == 0:
            return np.ones(0)
        solid = _deposit(pos, vol, self.lo, self.h, self.n, self.periodic)
        with np.errstate(invalid="ignore", divide="ignore"):
            eps = np.where(self.inside_volume > 1e-12 * np.prod(self.h),
                           1.0 - solid / np.maximum(self.inside_volume, 1e-300), 1.0)
        eps = np.clip(eps, self.eps_min, 1.0)
        return np.clip(_gather(pos, eps, self.lo, self.h, self.n, self.periodic), self.eps_min, 1.0)


# ---------------------------------------------------------------------------
# forces
# ---------------------------------------------------------------------------


@njit(cache=True)
def plug_forces(vel, omega, eps, d, vol, U, rho_f, mu, gz, closure, n_rz):
    """Drag, buoyancy and rotational drag of every grain (numba kernel).

    Parameters
    ----------
    vel, omega : (N, 3) arrays
        Grain velocity (m/s) and angular velocity (rad/s).
    eps : (N,) array
        Local voidage.
    d, vol : (N,) arrays
        Volume-equivalent diameter (m) and volume (m^3).
    U : float
        Superficial upward fluid velocity, m/s.
    rho_f, mu : float
        Fluid density (kg/m^3) and viscosity (Pa s).
    gz : float
        z component of gravity (m/s^2, negative).
    closure : int
        0 Di Felice (model B), 1 Richardson-Zaki (module docstring).
    n_rz : (N,) array
        Richardson-Zaki exponent per grain (used when ``closure == 1``).

    Returns
    -------
    forces, torques : (N, 3) arrays, N and N m
    """
    N = vel.shape[0]
    F = np.zeros((N, 3))
    T = np.zeros((N, 3))
    for i in range(N):  # serial: O(N) and cheap; threads cost more than they save per step
        e = eps[i]
        s0 = -vel[i, 0]
        s1 = -vel[i, 1]
        s2 = U / e - vel[i, 2]
        slip = math.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
        Re = rho_f * d[i] * e * slip / mu
        fsn = 1.0 + 0.15 * Re**0.687
        if closure == 0:
            lr = math.log10(max(Re, 1e-12))
            chi = 3.7 - 0.65 * math.exp(-0.5 * (1.5 - lr) ** 2)
            c = 3.0 * math.pi * mu * d[i] * fsn * e ** (-chi)
        else:
            c = 3.0 * math.pi * mu * d[i] * fsn * e ** (1.0 - n_rz[i])
        F[i, 0] = c * s0
        F[i, 1] = c * s1
        F[i, 2] = c * s2 - rho_f * vol[i] * gz
        r = 0.5 * d[i]
        cr = 8.0 * math.pi * mu * r * r * r
        T[i, 0] = -cr * omega[i, 0]
        T[i, 1] = -cr * omega[i, 1]
        T[i, 2] = -cr * omega[i, 2]
    return F, T


class PlugFlow:
    """External-force model of the ``plug`` scene: ``model(sim) -> (forces, torques)``.

    Parameters
    ----------
    superficial_velocity : float
        Upward superficial (Darcy) velocity ``U``, m/s (>= 0).
    fluid_density : float
        kg/m^3.
    viscosity : float
        Dynamic viscosity, Pa s.
    diameters, volumes : callable or array
        Per-grain volume-equivalent diameter (m) and volume (m^3): arrays indexed like
        the simulation's grains, or ``f(sim) -> array`` (grains added over time).
    particle_density : float
        Grain density, kg/m^3 (for ``u_mf``, the terminal velocity and the
        drag-relaxation time check).
    voidage : VoidageGrid or None
        Local voidage estimator; None uses ``eps = 1`` (dilute).
    closure : {"di_felice", "richardson_zaki"}
    gravity : float
        |g|, m/s^2 (gravity along -z).
    warn : bool
        Warn when ``U >= u_mf``.
    voidage_every : int
        Re-estimate the local voidage every this many calls (steps); grains move a
        tiny fraction of a voidage cell per step.

    Notes
    -----
    Explicit drag is stable only for ``dt`` well below the drag relaxation time
    ``tau_p = rho_p d^2 / (18 mu)``; :meth:`check_time_step` refuses ``dt > 0.2 tau_p``.
    """

    def __init__(self, superficial_velocity, fluid_density, viscosity, *, diameters, volumes,
                 particle_density, voidage=None, closure="di_felice", gravity=9.81, warn=True,
                 voidage_every=10):
        U = float(superficial_velocity)
        if not np.isfinite(U) or U < 0:
            raise ParameterError(f"plug superficial_velocity must be >= 0 m/s (upward), got {U}")
        if not fluid_density > 0:
            raise ParameterError(f"plug fluid_density must be positive (kg/m^3), got {fluid_density}")
        if not viscosity > 0:
            raise ParameterError(f"plug viscosity must be positive (Pa s), got {viscosity}")
        if closure not in ("di_felice", "richardson_zaki"):
            raise ParameterError(f"plug closure must be 'di_felice' or 'richardson_zaki', got {closure!r}")
        if particle_density <= fluid_density:
            raise ParameterError(
                f"grain density {particle_density} kg/m^3 is not above the fluid's {fluid_density}: "
                "the grains would float; lower plug fluid_density")
        self.U = U
        self.rho_f = float(fluid_density)
        self.mu = float(viscosity)
        self.rho_p = float(particle_density)
        self._d = diameters
        self._v = volumes
        self.voidage = voidage
        self.closure = closure
        self.g = float(gravity)
        self._warn = warn
        self._checked_n = -1
        self.u_mf = None
        self.last_eps = None
        self.voidage_every = max(1, int(voidage_every))
        self._calls = 0

    def _arrays(self, sim):
        d = self._d(sim) if callable(self._d) else self._d
        v = self._v(sim) if callable(self._v) else self._v
        return np.ascontiguousarray(d, float), np.ascontiguousarray(v, float)

    def terminal_velocity(self, d):
        """Single-grain terminal velocity (Schiller-Naumann) of diameter ``d``, m/s."""
        return terminal_velocity(self.rho_p, self.rho_f, self.mu, d, self.g)

    def check_time_step(self, dt, d):
        """Refuse a DEM step too long for explicit drag (``dt > 0.2 tau_p``)."""
        tau = self.rho_p * float(np.min(d)) ** 2 / (18.0 * self.mu)
        if dt > 0.2 * tau:
            raise ParameterError(
                f"DEM time step {dt:.3g} s exceeds 0.2 x the drag relaxation time "
                f"{tau:.3g} s (rho_p d^2 / 18 mu): lower the time step or the viscosity")
        return tau

    def __call__(self, sim):
        vel = np.ascontiguousarray(sim.velocities, float)
        om = np.ascontiguousarray(sim.omegas, float)
        n = vel.shape[0]
        if n == 0:
            return np.zeros((0, 3)), np.zeros((0, 3))
        d, v = self._arrays(sim)
        if n != self._checked_n:  # new grains: check fluidisation and the time step once
            self.u_mf = check_fluidisation(self.U, self.rho_f, self.rho_p, self.mu, d, self.g,
                                           warn=self._warn and self._checked_n < 0)
            self.check_time_step(sim.dt, d)
            self._n_rz = np.empty(n)
            if self.closure == "richardson_zaki":
                from ..references import richardson_zaki_n

                for du in np.unique(d):
                    ut = self.terminal_velocity(du)
                    self._n_rz[d == du] = richardson_zaki_n(self.rho_f * ut * du / self.mu)
            self._checked_n = n
        if self.last_eps is None or len(self.last_eps) != n or self._calls % self.voidage_every == 0:
            self.last_eps = self.voidage(sim.positions, v) if self.voidage is not None else np.ones(n)
        self._calls += 1
        eps = self.last_eps
        return plug_forces(vel, om, eps, d, v, self.U, self.rho_f, self.mu, -self.g,
                           0 if self.closure == "di_felice" else 1, self._n_rz)

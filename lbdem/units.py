"""Lattice <-> SI unit conversion: the one place where it happens.

The lattice Boltzmann solver works in lattice units (lu): voxel spacing dx = 1,
time step dt = 1, reference density rho = 1.  A physical problem is fixed by the
voxel size ``dx`` (m), the kinematic viscosity ``nu`` (m^2/s) and the fluid density
``rho`` (kg/m^3); the lattice viscosity ``nu_lu = (tau - 1/2) / 3`` then fixes the
time step ``dt = nu_lu dx^2 / nu``.

Permeability is geometric: ``k [m^2] = k_lu [voxel^2] * dx^2``, independent of the
viscosities.

Examples
--------
>>> u = LatticeUnits(dx=1e-5, nu=1e-6, tau=1.0)
>>> round(u.dt, 10)
1.66667e-05
>>> round(permeability_to_si(0.5, 1e-5) / 1e-11, 6)
5.0
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: one darcy in m^2
DARCY = 9.869233e-13


def nu_lattice(tau):
    """Lattice kinematic viscosity ``(tau - 1/2) / 3`` of relaxation time ``tau``."""
    return (tau - 0.5) / 3.0


def permeability_to_si(k_lu, dx):
    """Permeability from voxel^2 to m^2 (``dx`` the voxel size in m)."""
    return float(k_lu) * float(dx) ** 2


def permeability_to_lattice(k_m2, dx):
    """Permeability from m^2 to voxel^2."""
    return float(k_m2) / float(dx) ** 2


def m2_to_darcy(k_m2):
    """Permeability in darcy (1 D = 9.869233e-13 m^2)."""
    return float(k_m2) / DARCY


@dataclass(frozen=True)
class LatticeUnits:
    """Scales of one lattice: voxel size, viscosity, density.

    Parameters
    ----------
    dx : float
        Voxel size, m.
    nu : float
        Kinematic viscosity of the fluid, m^2/s (water 1e-6).
    tau : float
        Relaxation time (sets ``nu_lu``).
    rho : float
        Fluid density, kg/m^3.
    """

    dx: float
    nu: float = 1e-6
    tau: float = 1.0
    rho: float = 1000.0

    @property
    def nu_lu(self):
        return nu_lattice(self.tau)

    @property
    def dt(self):
        """Time step, s."""
        return self.nu_lu * self.dx ** 2 / self.nu

    def velocity_to_si(self, u_lu):
        """Velocity lu -> m/s."""
        return u_lu * self.dx / self.dt

    def velocity_to_lattice(self, u):
        """Velocity m/s -> lu."""
        return u * self.dt / self.dx

    def force_density_to_si(self, F_lu):
        """Body-force density (= pressure gradient) lu -> N/m^3 (Pa/m)."""
        return F_lu * self.rho * self.dx / self.dt ** 2

    def force_density_to_lattice(self, F):
        """Body-force density N/m^3 -> lu."""
        return F * self.dt ** 2 / (self.rho * self.dx)

    def pressure_to_si(self, p_lu):
        """Pressure lu -> Pa (``p_lu = rho_lu / 3`` deviations)."""
        return p_lu * self.rho * (self.dx / self.dt) ** 2

    def force_to_si(self, F_lu):
        """Force lu -> N (seed study Eq. 8: ``F nu^2 rho / (nu_lu^2 rho_lu)``)."""
        return F_lu * self.nu ** 2 * self.rho / self.nu_lu ** 2

    def reynolds(self, u_lu, length_lu):
        """Reynolds number ``u L / nu`` (identical in both unit systems)."""
        return u_lu * length_lu / self.nu_lu


def mach(u_lu):
    """Mach number of a lattice velocity (``cs = 1/sqrt(3)``)."""
    return abs(u_lu) * math.sqrt(3.0)

"""Packing scenes: plug-flow closure, insertion, vacuum/plug pours, CLI (small sizes)."""

import math
import warnings

import numpy as np
import pytest

from lbdem import references as ref
from lbdem.dem import drag
from lbdem.errors import ParameterError

# glass in a glycerol-water mixture: Stokes regime (Re_t ~ 0.08)
RHO_P, RHO_F, MU, D = 2500.0, 1000.0, 0.1, 1e-3


# --------------------------------------------------------------------------- closure
def test_terminal_velocity_schiller_naumann():
    ws = ref.stokes_settling_velocity(RHO_P, RHO_F, MU, D)
    ut = drag.terminal_velocity(RHO_P, RHO_F, MU, D)
    Re = RHO_F * ut * D / MU
    assert ut * (1 + 0.15 * Re**0.687) == pytest.approx(ws, rel=1e-9)
    # Stokes limit
    assert drag.terminal_velocity(RHO_P, RHO_F, 10.0, D) == pytest.approx(
        ref.stokes_settling_velocity(RHO_P, RHO_F, 10.0, D), rel=1e-4)
    # agrees with the Schiller-Naumann C_d of lbdem.references: drag = buoyant weight
    ut = drag.terminal_velocity(RHO_P, RHO_F, 1e-3, D)  # water, Re ~ 100
    Re = RHO_F * ut * D / 1e-3
    F = ref.drag_force(ref.cd_schiller_naumann(Re), RHO_F, ut, D)
    assert F == pytest.approx((RHO_P - RHO_F) * 9.81 * math.pi * D**3 / 6, rel=1e-9)


def test_di_felice_chi():
    assert drag.di_felice_chi(1e-6) == pytest.approx(3.7, abs=1e-6)
    assert drag.di_felice_chi(10**1.5) == pytest.approx(3.05)  # minimum at log10 Re = 1.5


def _balance(U, eps, closure, n_rz=4.65):
    V = math.pi * D**3 / 6
    F, T = drag.plug_forces(np.zeros((1, 3)), np.array([[0.0, 0.0, 2.0]]), np.array([eps]),
                            np.array([D]), np.array([V]), U, RHO_F, MU, -9.81,
                            0 if closure == "di_felice" else 1, np.array([n_rz]))
    return F, T, RHO_P * V * 9.81


def test_single_grain_drag_buoyancy_and_torque():
    U = 1e-3
    F, T, W = _balance(U, 1.0, "di_felice")
    Re = RHO_F * U * D / MU
    Fd = 3 * math.pi * MU * D * U * (1 + 0.15 * Re**0.687)
    Fb = RHO_F * math.pi * D**3 / 6 * 9.81
    assert F[0, 2] == pytest.approx(Fd + Fb, rel=1e-12)
    assert F[0, 0] == 0 and F[0, 1] == 0
    assert T[0, 2] == pytest.approx(-8 * math.pi * MU * (D / 2) ** 3 * 2.0, rel=1e-12)


@pytest.mark.parametrize("eps", [0.5, 0.7, 0.9])
def test_grain_at_rest_in_bed_balances_at_richardson_zaki_flow(eps):
    """A grain at rest in a uniform bed of voidage eps is held by U = U_t eps^n."""
    ut = drag.terminal_velocity(RHO_P, RHO_F, MU, D)
    Re_t = RHO_F * ut * D / MU
    n = ref.richardson_zaki_n(Re_t)
    # Richardson-Zaki closure: exact balance at the RZ flow (Stokes: to O(Re))
    F, _, W = _balance(ut * eps**n, eps, "richardson_zaki", n)
    assert F[0, 2] == pytest.approx(W, rel=0.02)
    # Di Felice (model B): balance at eps^(chi + 1), chi + 1 = 4.70 vs Richardson-Zaki's 4.65
    F, _, W = _balance(ut * eps**n, eps, "di_felice")
    assert F[0, 2] == pytest.approx(W, rel=0.05)


def test_voidage_grid_uniform_and_cylinder():
    L = 8e-3
    a = 0.5e-3
    g = (np.arange(8) + 0.5) * 1e-3
    P = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    V = np.full(len(P), 4 / 3 * math.pi * a**3)
    grid = drag.VoidageGrid((0, 0, 0), (L, L, L), 2e-3, periodic=(True, True, True))
    eps = grid(P, V)
    assert eps == pytest.approx(1 - math.pi / 6, rel=1e-9)
    # cylinder: node volumes cut to the inside; a column of touching spheres along the axis
    R = 2e-3
    cyl = drag.VoidageGrid((0, 0, 0), (2 * R, 2 * R, 8e-3), 1e-3,
                           inside=lambda p: (p[:, 0] - R) ** 2 + (p[:, 1] - R) ** 2 <= R * R)
    assert cyl.inside_volume.sum() == pytest.approx(math.pi * R * R * 8e-3, rel=0.02)


def test_minimum_fluidisation_warning():
    umf = ref.u_mf(RHO_F, RHO_P, MU, D)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert drag.check_fluidisation(0.5 * umf, RHO_F, RHO_P, MU, [D, 2 * D]) == pytest.approx(umf)
    with pytest.warns(drag.FluidisationWarning, match="minimum fluidisation"):
        drag.check_fluidisation(umf, RHO_F, RHO_P, MU, D)
    with pytest.raises(ParameterError, match="float"):
        drag.PlugFlow(0.0, 3000.0, MU, diameters=[D], volumes=[1e-9], particle_density=RHO_P)
    pf = drag.PlugFlow(0.0, RHO_F, MU, diameters=[D], volumes=[1e-9], particle_density=RHO_P)
    with pytest.raises(ParameterError, match="drag relaxation time"):
        pf.check_time_step(1e-3, [D])


# --------------------------------------------------------------------------- insertion
def test_insertion_sites_never_overlap_and_fit_container():
    from scipy.spatial.distance import pdist

    from lbdem.dem.insertion import Inserter, lattice_sites

    rng = np.random.default_rng(0)
    cyl = {"kind": "cylinder", "lo": [0, 0, 0], "hi": [6e-3, 6e-3, 1.0], "centre": [3e-3, 3e-3],
           "radius": 3e-3, "periodic": [False] * 3}
    p = lattice_sites(cyl, 0.5e-3, 2e-3, 50, rng=rng)
    assert len(p) >= 50 and pdist(p).min() >= 1e-3
    assert np.hypot(p[:, 0] - 3e-3, p[:, 1] - 3e-3).max() <= 2.5e-3 and p[:, 2].min() >= 2.5e-3
    ins = Inserter(np.zeros(25, int), [0.5e-3], cyl, group_size=10, rest_speed=0.01, max_interval=0.2, rng=rng)
    sids, pos, q = ins.next_group(0.0, np.zeros((0, 3)), np.zeros(0, int))
    assert len(sids) == 10 and np.allclose(np.linalg.norm(q, axis=1), 1)
    v = np.full(10, 0.02)
    assert not ins.due(0.1, v)          # last group still moving, interval not over
    assert ins.due(0.1, v * 0.4)        # nearly at rest
    assert ins.due(0.21, v)             # interval over
    sids, pos2, _ = ins.next_group(0.21, pos, sids)
    assert pos2[:, 2].min() - 0.5e-3 >= pos[:, 2].max() + 0.5e-3 - 1e-12  # above the bed top

"""Plane Poiseuille channels: TRT (magic 3/16) + half-way bounce-back is exact.

With the wall half-way between the last fluid node and the first solid one, the
nodal velocity is exactly ``u(y) = F / (2 nu) y (w - y)`` at ``y = j + 1/2``; its
mean over the w nodes is ``F (w^2 + 1/2) / (12 nu)``, so the permeability of a
channel of width w in a period H is ``k = (w^2 + 1/2) / 12 * w / H`` (voxel^2).
(The continuous mean gives w^2/12; the +1/2 is the nodal sampling.  A solver that
adds a full instead of half a body force to the velocity is off by ``nu * porosity``,
+44 % at w = 2 and tau = 1.)
"""

import numpy as np
import pytest

from lbdem.lbm import Solver, permeability


def channel(w, n_along=1, normal="y"):
    """Channel of width w between two one-voxel walls, periodic; shape per normal axis."""
    H = w + 2
    shape = {"z": (H, n_along, n_along), "y": (n_along, H, n_along), "x": (n_along, n_along, H)}[normal]
    pore = np.ones(shape, bool)
    ax = "zyx".index(normal)
    sl = [slice(None)] * 3
    sl[ax] = [0, H - 1]
    pore[tuple(sl)] = False
    return pore


def exact_k(w):
    return (w * w + 0.5) / 12.0 * w / (w + 2)


@pytest.mark.parametrize("w", [2, 4, 8])
@pytest.mark.parametrize("tau", [0.55, 0.8, 1.0, 1.5, 2.0])
def test_trt_channel_exact(w, tau):
    r = permeability(channel(w), 1e-6, axis="z", tau=tau, tol=1e-12, boundary="periodic",
                     progress=False, max_steps=400000)
    assert r.converged
    assert r.k_lu == pytest.approx(exact_k(w), rel=1e-6)
    assert r.porosity == pytest.approx(w / (w + 2))
    assert r.k_m2 == pytest.approx(r.k_lu * 1e-12, rel=1e-12)


def test_channel_nodal_profile_and_axes():
    """The velocity field is the nodal parabola, for every flow axis and wall normal."""
    w, F, tau = 6, 1e-6, 0.9
    nu = (tau - 0.5) / 3
    y = np.arange(w) + 0.5
    prof = F / (2 * nu) * y * (w - y)
    for axis, normal in (("z", "y"), ("x", "z"), ("y", "x"), ("x", "y")):
        pore = channel(w, n_along=3, normal=normal)
        s = Solver(pore, boundary="periodic", axis=axis, tau=tau, body_force_lu=F)
        s.step(6000)
        u = s.velocity()  # (ux, uy, uz) on [z, y, x]
        comp = {"x": 0, "y": 1, "z": 2}[axis]
        ax = "zyx".index(normal)
        line = np.moveaxis(u[comp], ax, 0)[1:-1, 1, 1]
        np.testing.assert_allclose(line, prof, rtol=1e-6)
        others = [c for c in range(3) if c != comp]
        assert np.abs(u[others]).max() < 1e-12 * prof.max() + 1e-18
        assert s.permeability_lu() == pytest.approx(exact_k(w), rel=1e-6)


def test_bgk_channel_depends_on_tau():
    """BGK with half-way bounce-back puts the wall off the half-way point (tau-dependent)."""
    k = [permeability(channel(4), 1e-6, collision="bgk", tau=t, tol=1e-11, boundary="periodic",
                      progress=False).k_lu for t in (0.6, 2.0)]
    assert abs(k[1] / k[0] - 1) > 0.05

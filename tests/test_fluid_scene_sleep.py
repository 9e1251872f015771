"""Sleeping grains in the fluid scene become static walls of the lattice (lbdem/dem/fluid_scene.py).

A sleeping grain (lbdem.dem.sleep) is at rest where the engine mapped it; at the next
rebuild its solid nodes become static nodes of the stream table (half-way bounce-back, as
the moving links give a grain at rest) and it leaves the engine's particles, links and
mapping.  The fluid the awake grains feel must not change.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_fluid_scene_lattice import D, _model


def _settled_then_two_sleep(static):
    fl, sim, _ = _model(n=11)
    fl.static_sleepers = static
    sim.step(6000)  # the group lands
    z = sim.positions[:, 2]
    low = z < np.sort(z)[4]  # the four lowest grains sleep
    sim.set_asleep(low)
    # one more grain, released above the bed: the engine is rebuilt
    sim.add(0, [[2.5 * D, 2.5 * D, z.max() + 1.6 * D]])
    sim.step(600)
    return fl, sim, low


@pytest.mark.slow
def test_static_sleepers_leave_the_fluid_the_awake_grains_feel_unchanged():
    fa, sa, low = _settled_then_two_sleep(True)
    fb, sb, _ = _settled_then_two_sleep(False)
    k = int(low.sum())
    assert k == 4
    assert fa.engine.P == sa.n - k and fb.engine.P == sb.n  # 4 grains left the engine's particles
    assert fa.engine.n_static > 0 and fb.engine.n_static == 0
    assert len(fa.static_nodes) == k and fa.static_steps > 0
    awake = ~np.r_[low, False]
    # the same fluid: the awake grains' forces and paths are bit for bit those with the
    # sleepers as particles at rest (static half-way bounce-back = moving links at rest)
    assert np.array_equal(fa.F[awake], fb.F[awake])
    assert np.array_equal(sa.positions, sb.positions)
    assert np.all(fa.F[~awake] == 0)  # a static grain gets no force (the DEM holds it)
    # woken: the static grains are particles again at the next LB step
    sa.set_asleep(np.zeros(sa.n, bool))
    sa.step(fa.n_sub)
    assert fa.engine.P == sa.n and fa.engine.n_static == 0 and not fa.static_nodes



def test_static_sleepers_are_kept_in_the_fluid_checkpoint(tmp_path):
    """save_state / load_state keep the static grains: the restored engine has the same
    particles, static nodes and populations."""
    import h5py
    from test_fluid_scene_lattice import CFG, _source

    from lbdem.dem.fluid_scene import LatticeFluid
    from lbdem.dem.scenes import build_container, merge_config

    fa, sa, low = _settled_then_two_sleep(True)
    with h5py.File(tmp_path / "c.h5", "w") as h:
        fa.save_state(h.create_group("forces"))
    cfg = merge_config(CFG)
    src = _source(11)
    container, _ = build_container(cfg, src)
    fb = LatticeFluid(src, cfg, container)
    fb._holder["sids"] = fa._holder["sids"]
    with h5py.File(tmp_path / "c.h5") as h:
        fb.load_state(h["forces"], sa)
    ea, eb = fa.engine, fb.engine
    assert eb.P == ea.P == sa.n - int(low.sum()) and np.array_equal(fb.eidx, fa.eidx)
    assert sorted(fb.static_nodes) == sorted(fa.static_nodes) == np.flatnonzero(low).tolist()
    assert np.array_equal(eb.owner, ea.owner) and eb.n_static == ea.n_static > 0
    assert np.array_equal(eb.f, ea.f) and eb.steps == ea.steps

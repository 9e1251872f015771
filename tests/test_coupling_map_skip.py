"""The coupling engine's exact mapping skip (lbdem.coupling.mapping.map_particles_skip):
particles whose pose is bitwise that of their last mapping are not re-mapped, and the run
is bitwise the one that maps every particle every step; the fluid scene's map tolerance."""

import dataclasses
import math

import numpy as np
import pytest

from lbdem.coupling import mapping as mp


def _engine(tmp_path, walls="halfway"):
    from ellipsoid_library import write_ellipsoid_library

    from lbdem.coupling.case import case_from_dict
    from lbdem.coupling.methods import simulation

    lib = tmp_path / "lib.h5"
    if not lib.exists():
        write_ellipsoid_library(lib, np.array([5e-3, 4e-3, 3.5e-3]), 0.5e-3, 0.02, grain_id=3)
    sph = lambda x, d=8e-3: {"shape": "sphere", "diameter": d, "density": 2000.0,  # noqa: E731
                             "position": [v * 1e-3 for v in x], "motion": "prescribed"}
    grain = {"shape": "library", "density": 2000.0, "library": {"file": str(lib), "grain": 3},
             "position": [14.2e-3, 24.3e-3, 9.1e-3], "quaternion": [math.cos(0.2), 0.0, math.sin(0.2), 0.0],
             "motion": "prescribed"}
    grain2 = dict(grain, position=[22.6e-3, 24.1e-3, 9.4e-3])
    parts = [sph((10.2, 10.3, 16.1)),   # 0 moves into 1, stops; then 1 leaves (higher index)
             sph((16.6, 10.4, 16.3)),   # 1
             sph((10.1, 20.2, 16.2)),   # 2 moving -x, overlapping 3 (lower index leaves)
             sph((3.6, 20.1, 16.4)),    # 3 at rest
             sph((0.8, 4.2, 4.3)),      # 4 at rest across the periodic x face
             sph((26.9, 4.1, 4.2)),     # 5 moving +x into 4 across the face
             grain,                     # 6 held (V, Om not zero; pose kept)
             grain2]                    # 7 moving grain next to 6, rotating
    # validated one particle at a time (overlapping particles are refused by the case
    # checks; the fluid scene builds its grains the same way)
    base = {"domain": {"size": [32e-3] * 3, "voxel_size": 1e-3, "boundary": ["periodic"] * 3},
            "fluid": {"density": 1000.0, "viscosity": 1e-3, "tau": 0.8},
            "gravity": [0, 0, 0], "numerics": {"walls": walls},
            "time": {"duration": 1.0, "output_interval": 1.0}}
    specs = [case_from_dict(dict(base, particles=[p]), source="map skip test").particles[0] for p in parts]
    case = dataclasses.replace(case_from_dict(dict(base, particles=parts[:1])), particles=tuple(specs))
    return simulation(case, progress=False)


def _setup(eng):
    s = eng.dx / eng.dt  # lattice velocity -> m/s
    eng.V[0] = [0.04 * s, 0.0, 0.01 * s]
    eng.V[2] = [-0.05 * s, 0.01 * s, 0.0]
    eng.V[5] = [0.045 * s, 0.0, 0.0]
    eng.V[6] = [0.01 * s, -0.02 * s, 0.005 * s]
    eng.Om[6] = [0.0, 0.003 / eng.dt, 0.0]
    eng.hold[6] = True
    eng.V[7] = [0.02 * s, 0.0, -0.01 * s]
    eng.Om[7] = [0.004 / eng.dt, 0.0, 0.002 / eng.dt]


@pytest.mark.parametrize("walls", ["halfway", "interpolated"])
def test_skip_is_bitwise_the_full_mapping(tmp_path, walls):
    """Some particles frozen (at rest or held), some moving past, into and out of them (and
    across a periodic face): after 60 LB steps f, owner, F, T and the mass accounting equal
    those of the engine that maps every particle every step, bit for bit."""
    a = _engine(tmp_path, walls)
    b = _engine(tmp_path, walls)
    b.map_skip = False
    for e in (a, b):
        _setup(e)
    n_diff = 0
    for n in range(60):
        if n == 25:  # 0 stops where it moved into 1 (nodes inside it are 1's); 1 leaves
            for e in (a, b):
                e.V[0] = 0.0
                e.V[1] = [0.05 * e.dx / e.dt, 0.0, 0.0]
        a.step(1)
        b.step(1)
        n_diff += int(np.count_nonzero(a.owner != b.owner))
    assert n_diff == 0
    assert np.array_equal(a.f, b.f)
    for k in ("F_lu", "T_lu", "F_si", "T_si", "X", "Q"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
    assert a.mass_covered == b.mass_covered and a.mass_refilled == b.mass_refilled
    assert a.mass_covered > 0 and a.mass_refilled > 0  # the moving particles did cover / uncover
    # the held grain kept its pose; its surface velocity acted (force differs from rest)
    assert np.array_equal(a.X[6], np.array([14.2e-3, 24.3e-3, 9.1e-3]))


def test_frozen_particle_is_not_visited_unless_dirty(tmp_path):
    """The kernel really skips: a node of a frozen, clean particle set to fluid behind its
    back stays fluid; marked dirty the particle takes it again (the full mapping's result)."""
    e = _engine(tmp_path)
    Xl = e.X / e.dx
    per = e.periodic.astype(np.int64)
    own = np.argwhere(e.owner == 0)[0]
    e.owner[tuple(own)] = mp.FLUID
    args = lambda: (e.owner, per, Xl, e.kind, e.prm, e.R, e.ls_sdf, e.ls_off, e.ls_shape,  # noqa: E731
                    e.ls_org, e.ls_h, e.box, e.box.copy(), e.f, e.Ns, np.zeros(64, np.int64),
                    np.zeros(64, np.int64), False, *e._F_int, np.zeros((e.P, 3)), False)
    frozen = np.ones(e.P, np.bool_)
    dirty = np.zeros(e.P, np.bool_)
    nu, ncov, _ = mp.map_particles_skip(*args(), frozen, dirty)
    assert (nu, ncov) == (0, 0) and e.owner[tuple(own)] == mp.FLUID
    dirty[0] = True
    nu, ncov, _ = mp.map_particles_skip(*args(), frozen, dirty)
    assert (nu, ncov) == (0, 1) and e.owner[tuple(own)] == 0 and not dirty[0]


def _resting_spheres(tol):
    """Nine 2 mm spheres (2500 kg/m^3) resting on the floor of the fluid scene's periodic box
    (tests/test_fluid_scene_lattice.py's settings: 0.05 Pa s, 6 voxels per d), the fluid at rest."""
    from test_fluid_scene_lattice import CFG, RHO_P, D, _source

    from lbdem.dem.fluid_scene import LatticeFluid
    from lbdem.dem.scenes import _material, build_container, merge_config
    from lbdem.dem.simulation import Simulation

    cfg = merge_config({**CFG, "fluid": {**CFG["fluid"], "map_tolerance": tol}})
    src = _source(9)
    container, bed = build_container(cfg, src)
    fl = LatticeFluid(src, cfg, container)
    fl._holder["sids"] = np.zeros(9, np.int64)
    sim = Simulation(src.shapes, _material(cfg, RHO_P), container, gravity=(0.0, 0.0, -9.81),
                     bed_height=bed, progress=False, threads=1)
    sim.external = fl
    g = (np.arange(3) + 0.5) * (5 * D / 3)
    pos = np.array([(x, y, 0.5 * D) for x in g for y in g]) + np.asarray(container.lo)[None, :]
    pos[:, 2] += 1e-3 * D * np.arange(9)  # slightly above the floor: they settle
    sim.add(np.zeros(9, np.int64), pos)
    return fl, sim, D


def test_fluid_scene_map_tolerance_holds_resting_grains_at_their_mapped_pose():
    """Grains settling onto the floor: with fluid.map_tolerance 0.01 voxel a grain is handed
    to the engine at the pose it mapped last while its pose moved less than that (engine.X
    bitwise unchanged, hold set), else at the DEM's pose moved on by its velocity; most
    grain-steps are held; after 400 LB steps the heights agree with map_tolerance 0 within
    1e-4 d (the nodes lag by at most 0.01 voxel = 1.7e-3 d) and the forces within 2 % of
    the grains' buoyant weight."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a, sa, D = _resting_spheres(0.01)
        b, sb, _ = _resting_spheres(0.0)
    sa.step(1)
    sb.step(1)
    n_sub = a.n_sub
    rec = {"held": 0, "moved": 0}
    orig = a._lb_step

    def spy(sim):
        Xm, Xd = a.engine.X.copy(), a._positions(sim)
        orig(sim)
        e = a.engine
        hold = e.hold
        rec["held"] += int(hold.sum())
        rec["moved"] += int((~hold).sum())
        assert np.array_equal(e.X[hold], Xm[hold])
        np.testing.assert_allclose(e.X[~hold], Xd[~hold] + e.V[~hold] * e.dt, rtol=0, atol=1e-15)

    a._lb_step = spy
    for _ in range(400):
        sa.step(n_sub)
        sb.step(n_sub)
    assert rec["held"] > 0.5 * 400 * 9 and rec["moved"] > 0, rec
    assert a.info["fluid"]["map_tolerance"] == 0.01
    za, zb = sa.positions[:, 2], sb.positions[:, 2]
    assert np.abs(za - zb).max() < 1e-4 * D, np.abs(za - zb).max() / D
    w = (2500.0 - 1000.0) * math.pi / 6 * D ** 3 * 9.81
    assert np.abs(a.F - b.F).max() < 0.02 * w, np.abs(a.F - b.F).max() / w


def test_fluid_scene_map_tolerance_must_not_be_negative():
    from lbdem.errors import ParameterError

    with pytest.raises(ParameterError, match="fluid.map_tolerance"):
        _resting_spheres(-0.1)


def test_parallel_inside_pass_is_bitwise_the_serial_mapping(tmp_path, monkeypatch):
    """The level-set grains' centre-inside tests computed in parallel before the serial owner
    updates (mapping.inside_pass, engine._inside_pass) give the serial mapping's run bit for
    bit; every code it wrote is the test at that node."""
    import numba

    from lbdem.coupling import engine as eng_mod

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs two numba threads")
    calls = []
    orig = mp.inside_pass

    def spy(*args):
        orig(*args)
        calls.append((args[2].copy(), args[11].copy(), args[12].copy(), args[-2].copy(), args[-1].copy()))

    a = _engine(tmp_path)
    b = _engine(tmp_path)
    for e in (a, b):
        _setup(e)
        e.serial_below = 0  # the 32^3 lattice on two threads
        e.threads = 2
    monkeypatch.setattr(mp, "inside_pass", spy)
    for _n in range(40):
        monkeypatch.setattr(eng_mod, "PARALLEL_MAP", 1)
        a.step(1)
        monkeypatch.setattr(eng_mod, "PARALLEL_MAP", 10 ** 9)
        b.step(1)
    assert len(calls) == 40  # the pass ran on every step of a, never on b's
    assert np.array_equal(a.owner, b.owner) and np.array_equal(a.f, b.f)
    for k in ("F_lu", "T_lu", "X", "Q"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
    assert a.mass_covered == b.mass_covered and a.mass_refilled == b.mass_refilled
    # the codes of the last pass are the centre test at their nodes
    Xl, box0, box1, off, pre = calls[-1]
    nz, ny, nx = a.owner.shape
    dims = np.array([nx, ny, nz])
    lo, hi = np.empty(3, np.int64), np.empty(3, np.int64)
    n_tested = 0
    for p in np.flatnonzero(off >= 0):
        mp._visit_box(p, box0, box1, dims, a.periodic.astype(np.int64), lo, hi)
        sh = hi - lo
        codes = pre[off[p]:off[p] + int(np.prod(sh))].reshape(sh[2], sh[1], sh[0])
        for tk, tj, ti in np.argwhere(codes != mp.PRE_NONE):
            r = np.array([lo[0] + ti, lo[1] + tj, lo[2] + tk]) + 0.5 - Xl[p]
            want = mp.inside(p, r[0], r[1], r[2], a.kind, a.prm, a.R, a.ls_sdf, a.ls_off, a.ls_shape,
                             a.ls_org, a.ls_h)
            assert (codes[tk, tj, ti] == mp.PRE_IN) == want
            n_tested += 1
    assert n_tested > 500  # the two grains' nodes within their outer radii

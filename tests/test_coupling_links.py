"""The engine's per-particle link lists (lbdem.coupling.links): the half-way bounce-back served
from a particle's list while its links cannot have changed is bitwise the bounce-back that
scans every particle every LB step."""

import numpy as np
from test_coupling_map_skip import _engine, _setup


def test_link_lists_are_bitwise_the_scan(tmp_path):
    """Spheres and level-set grains at rest, held (velocity acting, pose kept), moving into and
    out of each other and across a periodic face: after 60 LB steps f, owner, F and T equal
    those of the engine that scans every link every step, bit for bit; the resting particles'
    links were served from their lists."""
    a = _engine(tmp_path)
    b = _engine(tmp_path)
    assert a.link_lists
    b.link_lists = False
    for e in (a, b):
        _setup(e)
    listed = 0
    for n in range(60):
        if n == 25:  # 0 stops where it moved into 1; 1 leaves (uncovers next to 0)
            for e in (a, b):
                e.V[0] = 0.0
                e.V[1] = [0.05 * e.dx / e.dt, 0.0, 0.0]
        a.step(1)
        b.step(1)
        # particles whose links came from their list this step: clean after the pass, list valid
        listed += int(np.count_nonzero(a._lk_n[:a.P] >= 0))
        assert np.array_equal(a.F_lu, b.F_lu) and np.array_equal(a.T_lu, b.T_lu), n
    assert np.array_equal(a.owner, b.owner)
    assert np.array_equal(a.f, b.f)
    for k in ("F_si", "T_si", "X", "Q"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
    assert np.array_equal(a._count, b._count)
    assert listed > 60 * 2  # the resting / held particles (3, 4, 6) were served from lists
    # a particle at rest far from the moving ones keeps a valid list
    assert a._lk_n[3] == a._count[3] > 0


def test_owner_change_next_to_a_clean_particle_marks_it(tmp_path):
    """Nodes next to a resting particle covered / uncovered by another particle make the
    resting one's links dirty (the mapping's link flags); a resting particle far from any
    change stays clean, and the pass is bitwise the scan."""
    e = _engine(tmp_path)
    b = _engine(tmp_path)
    b.link_lists = False
    s = e.dx / e.dt
    for x in (e, b):
        x.step(2)
        x.V[2] = [-0.09 * s, 0.0, 0.0]  # 2 (overlapping 3) moves further into 3
    assert not e._ldirty[3] and e._lk_n[3] >= 0
    marked = 0
    for _ in range(4):
        # an LB step by hand, to look at the flags between the mapping and the boundary pass
        e._sweep()
        e._forces_si()
        e._move()
        e._map()
        assert e._ldirty[2] and not e._ldirty[4]  # 2 moved; 4 is far from it
        marked += int(e._ldirty[3])  # 2 covered / uncovered nodes in 3's box
        e._boundary()
        b.step(1)
    assert marked >= 1
    assert np.array_equal(e.F_lu, b.F_lu) and np.array_equal(e.T_lu, b.T_lu)
    assert np.array_equal(e.f, b.f) and np.array_equal(e.owner, b.owner)


def test_level_set_outer_radius_skip_is_exact(tmp_path):
    """The mapping's outer-radius skip for level-set grains (engine prm[:, 1]) gives the owners
    of the full trilinear test at every node: both grains mapped afresh, rotated and moved to
    sub-voxel offsets, with and without the radius; the radius bounds the grain (no node
    inside beyond it) and is tight (within two voxels of the farthest node inside)."""
    from lbdem.coupling import mapping as mp

    e = _engine(tmp_path)
    ls = np.flatnonzero(e.kind == mp.LEVELSET)
    assert ls.size == 2 and np.all(e.prm[ls, 1] > 0)
    per = e.periodic.astype(np.int64)
    dims = np.array(e.dims, np.int64)
    rng = np.random.default_rng(5)
    from lbdem.rotations import quat_to_matrix

    for trial in range(3):
        Xl = e.X / e.dx + rng.uniform(-0.5, 0.5, (e.P, 3))
        q = rng.normal(size=(e.P, 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        R = quat_to_matrix(q, normalise=False).reshape(e.P, 3, 3)
        owners = []
        for prm in (e.prm, np.where(np.arange(4)[None, :] == 1, 0.0, e.prm)):
            own = np.full(e.dims, mp.FLUID, np.int32)
            box = np.zeros((e.P, 6), np.int64)
            mp.bounding_boxes(Xl, e.bound_lu, dims, per, box)
            old = box.copy()
            old[:, 1::2] = old[:, 0::2]
            mp.map_particles(own, per, Xl, e.kind, prm, R, e.ls_sdf, e.ls_off, e.ls_shape, e.ls_org, e.ls_h,
                             old, box, e.f, e.Ns, np.zeros(4096, np.int64), np.zeros(4096, np.int64), False,
                             *e._F_int, np.zeros((e.P, 3)), True)
            owners.append(own)
        assert np.array_equal(owners[0], owners[1]), trial
        for p in ls:
            k, j, i = np.nonzero(owners[1] == p)
            d = np.stack([i + 0.5, j + 0.5, k + 0.5], axis=1) - Xl[p]
            L = np.array(e.dims[::-1], float)
            d -= L * np.round(d / L)
            r = np.sqrt(np.sum(d * d, axis=1))
            assert r.size > 100 and r.max() < e.prm[p, 1] < r.max() + 2.0

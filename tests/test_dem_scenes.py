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


def test_periodic_box_layer_holds_as_many_sites_as_the_bounding_spheres_allow():
    """Issue 10: the seed sand's 6 d periodic box (1.7375 mm) with groups of bounding
    radius 0.35 mm: 2 x 2 sites a layer (spacing 2 r_b (1 + gap), a random shift of the
    row, jitter only within the slack), not one (the jitter used to widen the spacing to
    2.7 r_b: a ten-layer column); no two bounding spheres meet across the period."""
    from lbdem.dem.insertion import lattice_sites

    L, rb, gap = 1.7375e-3, 0.35e-3, 0.1
    box = {"kind": "box", "lo": [0, 0, 0], "hi": [L, L, np.inf], "periodic": [True, True, False]}
    xs = []
    for seed in range(5):
        p = lattice_sites(box, rb, 0.0, 10, gap=gap, jitter=0.25, rng=np.random.default_rng(seed))
        assert len(p) == 12  # 3 layers of 2 x 2
        d = p[:, None, :] - p[None, :, :]
        d[..., :2] -= L * np.round(d[..., :2] / L)  # nearest periodic image
        r = np.sqrt((d**2).sum(-1))
        np.fill_diagonal(r, np.inf)
        assert r.min() >= 2 * rb * (1 + gap) * (1 - 1e-12)
        s_z = 2 * rb * (1 + gap) + 2 * 0.25 * rb
        assert p[:10, 2].max() - p[:10, 2].min() <= 2 * s_z + 2 * 0.25 * rb  # ten grains in 3 layers
        assert np.all((p[:, :2] >= 0) & (p[:, :2] < L))
        xs.append(np.sort(p[:, 0])[0])
    assert np.ptp(xs) > 0.05 * L  # the row is shifted at random, not fixed at the cell centres


def test_group_of_mixed_sizes_is_layered_largest_first_and_stands_lower():
    """Issue 10: a group of ten sand grains of bounding radii 0.11-0.42 mm in the 6 d periodic
    box: laid out as a rain of its own grains, largest at the bottom, each layer spaced for its
    grains: no two bounding spheres meet (periodic images included), and the group stands
    lower than on one lattice spaced for its largest grain (which has one site a layer here)."""
    from lbdem.dem.insertion import Inserter, lattice_sites

    L = 1.7375e-3
    box = {"kind": "box", "lo": [0, 0, 0], "hi": [L, L, np.inf], "periodic": [True, True, False]}
    radii = np.array([0.42, 0.30, 0.26, 0.22, 0.21, 0.20, 0.18, 0.16, 0.13, 0.11]) * 1e-3
    for seed in range(4):
        rng = np.random.default_rng(seed)
        perm = rng.permutation(10)
        ins = Inserter(perm, radii, box, group_size=10, rng=rng)
        sids, pos, _ = ins.next_group(0.0, np.zeros((0, 3)), np.zeros(0, np.int64))
        r = radii[sids]
        d = pos[:, None, :] - pos[None, :, :]
        d[..., :2] -= L * np.round(d[..., :2] / L)
        dist = np.sqrt((d**2).sum(-1))
        np.fill_diagonal(dist, np.inf)
        assert np.all(dist >= (r[:, None] + r[None, :]) * (1 - 1e-12))
        assert pos[np.argmax(r), 2] == pos[:, 2].min()  # the largest grain in the lowest layer
        assert np.all(pos[:, 2] - r >= -1e-15) and np.all((pos[:, :2] >= 0) & (pos[:, :2] < L))
        one = lattice_sites(box, radii.max(), 0.0, 10, gap=0.1, jitter=0.25, rng=np.random.default_rng(seed))
        assert (pos[:, 2] + r).max() < 0.5 * (one[:10, 2] + radii.max()).max()


def test_rain_of_mixed_sizes_is_layered_by_the_grains_in_each_layer():
    """Regression (issue 11, user stack): one merged segment of 2.5 x the others' bounding
    radius spaced the whole rain for itself (5 sites a layer in a 10 d cylinder instead of
    ~46: a column 0.5 m tall, which the plug pour could not settle from within 3 s).  Each
    layer is now spaced for its own largest grain: no two bounding spheres intersect,
    every grain is inside the cylinder, and the column is about as tall as the grains'
    own layers need, not as tall as a lattice of the largest grain."""
    from scipy.spatial.distance import pdist, squareform

    from lbdem.dem.insertion import Inserter, lattice_sites

    R, r, gap, jit = 5e-3, 0.5e-3, 0.05, 0.1
    cyl = {"kind": "cylinder", "lo": [0, 0, 0], "hi": [2 * R, 2 * R, 1.0], "centre": [R, R],
           "radius": R, "periodic": [False] * 3}
    rng = np.random.default_rng(3)
    brad = np.array([r, 0.55e-3, 2.5 * r])          # two sphere sizes and one odd segment
    sids = rng.permutation(np.r_[np.zeros(400, int), np.ones(399, int), [2]])
    ins = Inserter(sids, brad, cyl, mode="rain", drop_height=5e-3, gap=gap, jitter=jit, rng=rng)
    got, pos, _ = ins.next_group(0.0, np.zeros((0, 3)), np.zeros(0, int))
    assert np.array_equal(got, sids) and ins.done
    rb = brad[got]
    dist = squareform(pdist(pos))
    np.fill_diagonal(dist, np.inf)
    assert np.all(dist >= (rb[:, None] + rb[None, :]) * (1 + gap) - 1e-12)
    assert np.all(np.hypot(pos[:, 0] - R, pos[:, 1] - R) + rb <= R + 1e-12)
    assert np.all(pos[:, 2] - rb >= 5e-3 - 1e-12)
    per_small = len(lattice_sites(cyl, 0.55e-3, 0.0, 1, gap=gap, jitter=jit))
    per_big = len(lattice_sites(cyl, 2.5 * r, 0.0, 1, gap=gap, jitter=jit))
    s_small = 2 * 0.55e-3 * (1 + gap + jit)
    s_big = 2 * 2.5 * r * (1 + gap + jit)
    top = pos[:, 2].max() - 5e-3
    assert per_big < per_small / 5
    assert top < 0.2 * (len(sids) / per_big) * s_big  # the single-lattice column
    assert top < (len(sids) / per_small + 2) * s_small + s_big  # its own layers + the one odd layer
    # grains of nearly one size (no outlier, as sphere-bed-A's: within 1.013 x) keep the one
    # lattice of the largest: the same sites as before, so the validated beds do not change
    sids = np.r_[np.zeros(40, int), np.ones(40, int)]
    a = Inserter(sids, brad, cyl, mode="rain", drop_height=5e-3, gap=gap, jitter=jit,
                 rng=np.random.default_rng(1)).next_group(0.0, np.zeros((0, 3)), np.zeros(0, int))[1]
    b = lattice_sites(cyl, 0.55e-3, 5e-3, 80, gap=gap, jitter=jit, rng=np.random.default_rng(1))[:80]
    assert np.array_equal(a, b)


def test_group_just_released_is_not_taken_for_at_rest():
    """Regression (issue 5 workflow): a group released at rest must fall before the next comes."""
    from lbdem.dem.insertion import Inserter

    cyl = {"kind": "cylinder", "lo": [0, 0, 0], "hi": [1e-2, 1e-2, 0.03], "centre": [5e-3, 5e-3],
           "radius": 5e-3, "periodic": [False] * 3}
    ins = Inserter(np.zeros(30, int), [1e-3], cyl, group_size=10, drop_height=2e-3, rest_speed=0.014,
                   max_interval=0.5, rng=np.random.default_rng(0))
    t_fall = math.sqrt(2 * (2e-3 + 2e-3) / 9.81)  # drop height + one bounding diameter
    assert ins.min_interval == pytest.approx(t_fall)
    ins.next_group(0.0, np.zeros((0, 3)), np.zeros(0, int))
    assert not ins.due(0.002, np.zeros(10))       # released at rest, still in the air
    assert ins.due(t_fall + 1e-6, np.zeros(10))   # fallen and at rest


def test_default_cylinder_height_holds_every_group():
    """Regression (issue 5 workflow): plug flow, d/D = 0.2 (as sphere-bed-A's library), default
    height, groups of 10.  Buoyancy and drag slow the fall below the rest speed (0.1 sqrt(g d))
    for the first check interval: without the free-fall wait every group was stacked in mid-air
    and the third raised 'grains do not fit'."""
    from lbdem.pack import pack

    d = 2e-3
    cfg = {"insertion": {"group_size": 10}, "stop": {"t_max": 0.3}, "output": {"interval": 0.0}}
    p = pack(_spheres(30, d=d, density=2650.0), "plug", cfg, seed=1, progress=False)
    s = p.settings
    assert s["groups"] >= 2 and p.n_particles == 10 * s["groups"]
    assert p.position[:, 2].max() < s["container"]["hi"][2]
    assert s["stop_reason"] == "time limit" and s["final_max_overlap_over_d"] < 0.005


# --------------------------------------------------------------------------- scenes (engine)
def _spheres(n, d=D, density=RHO_P):
    from lbdem.packing import ParticleSource

    return ParticleSource([{"kind": "sphere", "radius": d / 2}], np.array([n]), density)


def _hindered(N, phi, U_fraction, cell=4.0, t_max=0.04):
    """Mean grain velocity of a suspension settling in a periodic box against a plug flow."""
    from lbdem.pack import pack

    ut = drag.terminal_velocity(RHO_P, RHO_F, MU, D)
    n = ref.richardson_zaki_n(RHO_F * ut * D / MU)
    L = (N * math.pi * D**3 / 6 / phi) ** (1 / 3)
    U = U_fraction * ut * (1 - phi) ** n
    cfg = {"container": {"kind": "periodic", "size": [L, L, L]},
           "insertion": {"mode": "rain", "gap": 0.0, "jitter": 0.1},
           "stop": {"t_max": t_max, "ke_rel": 0.0, "speed_rel": 0.0}, "output": {"interval": t_max / 20},
           "plug": {"superficial_velocity": U, "fluid_density": RHO_F, "viscosity": MU, "voidage_cell": cell}}
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        p = pack(_spheres(N), "plug", cfg, progress=False)
    t = p.frames["time"]
    v = float(np.mean(np.nanmean(p.frames["velocity"][:, :, 2], axis=1)[t > 0.5 * t_max]))
    return p, v, U, ut, n, w


def test_single_grain_settles_at_schiller_naumann_terminal_velocity():
    # dilute: one grain in a box of 20 d; tau_p = 1.4 ms, 40 ms of settling
    p, v, U, ut, n, _ = _hindered(1, 6.5e-5, 0.5, cell=10.0)
    assert p.settings["scene"] == "plug"
    assert U - v == pytest.approx(ut, rel=0.01)  # slip = terminal velocity


def test_suspension_follows_richardson_zaki():
    """27 spheres at solid fraction 0.2 settle against a plug flow at eps (u_f - v) = U_t eps^n."""
    p, v, U, ut, n, w = _hindered(27, 0.2, 0.5)
    eps = 0.8
    slip = eps * (U / eps - v)
    assert slip / (ut * eps**n) == pytest.approx(1.0, abs=0.10)
    # a suspension is above minimum fluidisation: the scene says so
    assert any(issubclass(x.category, drag.FluidisationWarning) for x in w)
    assert p.settings["u_mf"] == pytest.approx(ref.u_mf(RHO_F, RHO_P, MU, D))


@pytest.mark.slow
def test_vacuum_pour_settles_with_small_overlap_and_writes_frames(tmp_path):
    from lbdem.packing import read_packing, write_packing
    from lbdem.voxelise import voxelise

    cfg = {"container": {"kind": "box", "size": [4 * D, 4 * D], "periodic_lateral": True},
           "insertion": {"group_size": 10}, "output": {"interval": 0.05}, "stop": {"t_max": 3.0}}
    from lbdem.pack import pack

    p = pack(_spheres(30), "vacuum", cfg, seed=5, progress=False)
    s = p.settings
    assert s["stop_reason"] == "at rest" and s["groups"] == 3 and p.n_particles == 30
    # default stiffness: settled-bed overlap below 0.5 % of d (issue 5)
    assert s["final_max_overlap_over_d"] < 0.005
    assert np.all(np.linalg.norm(p.velocity, axis=1) < 0.05 * math.sqrt(9.81 * D))  # stop criterion
    assert p.position[:, 2].min() > 0.5 * D * (1 - 0.005)
    f = p.frames
    assert np.all(np.diff(f["count"]) >= 0) and f["count"][-1] == 30
    assert np.allclose(np.diff(f["time"][:-1]), 0.05, atol=s["dt"] * 1.01 + 2e-3)
    write_packing(tmp_path / "p.h5", p)
    q = read_packing(tmp_path / "p.h5")
    assert np.array_equal(q.position, p.position) and q.settings["stop_reason"] == "at rest"
    ds = voxelise(q, D / 20)
    # 30 spheres of 1 mm in a 4 mm x 4 mm periodic column: solid = their volume
    solid = (~ds["pore"].values & ds["sample"].values).sum() * (D / 20) ** 3
    assert solid == pytest.approx(30 * math.pi * D**3 / 6, rel=0.01)


def _drag_over_weight(p):
    """Fluid drag on each grain of a plug-flow packing at rest / its buoyant weight."""
    s = p.settings
    cfg, pl = s["config"], s["config"]["plug"]
    c = p.container.to_dict()
    vol = np.array([sh.volume for sh in p.shapes])[p.shape_id]
    d = np.cbrt(6 * vol / np.pi)
    (cx, cy), R = c["centre"], c["radius"]
    grid = drag.VoidageGrid(c["lo"], c["hi"], pl["voidage_cell"] * np.mean(d), periodic=c["periodic"],
                            inside=lambda q: (q[:, 0] - cx) ** 2 + (q[:, 1] - cy) ** 2 <= R * R)
    n = len(d)
    F, _ = drag.plug_forces(np.zeros((n, 3)), np.zeros((n, 3)), grid(p.position, vol), d, vol,
                            s["superficial_velocity"], pl["fluid_density"], pl["viscosity"], -cfg["gravity"],
                            0, np.zeros(n))
    g = cfg["gravity"]
    return (F[:, 2] - pl["fluid_density"] * vol * g) / ((p.density - pl["fluid_density"]) * vol * g)


@pytest.mark.slow
def test_plug_pour_with_an_odd_grain_settles_unfluidised_as_the_vacuum_bed():
    """Regression (issue 11, user stack): a rain of 1 mm glass spheres in water with one odd
    grain of 2.5 d (a merged segment) in a 5 mm cylinder.  Spaced for the odd grain, the rain
    was one grain a layer, a column of 0.12 m that the plug pour (grains falling at their
    ~0.1 m/s terminal speed) could not settle from within 0.6 s.  Now it ends at rest, at
    U = 0.5 u_mf the drag on every grain is below half its buoyant weight (a bed, not a
    fluidised suspension), and the bed stands as tall as the vacuum pour's (within 1 d)."""
    from lbdem.pack import pack
    from lbdem.packing import ParticleSource

    src = ParticleSource([{"kind": "sphere", "radius": 0.5e-3}, {"kind": "sphere", "radius": 1.25e-3}],
                         np.array([40, 1]), 2500.0)
    cfg = {"density": 2500.0, "container": {"kind": "cylinder", "diameter": 5e-3},
           "material": {"friction": 0.1}, "insertion": {"mode": "rain", "drop_height": 2.0, "gap": 0.05,
                                                        "jitter": 0.1},
           "stop": {"t_max": 0.6}, "output": {"interval": 0.0}}
    beds = {sc: pack(src, sc, cfg, seed=2, progress=False) for sc in ("plug", "vacuum")}
    p = beds["plug"]
    assert p.settings["stop_reason"] == "at rest" and p.time < 0.6
    assert p.settings["u_over_umf"] == pytest.approx(0.5)
    r = _drag_over_weight(p)
    assert np.all(r > 0) and r.max() < 0.5

    def top(q):
        rad = np.array([sh.bounding_radius for sh in q.shapes])[q.shape_id]
        return float(np.max(q.position[:, 2] + rad))

    assert beds["vacuum"].settings["stop_reason"] == "at rest"
    assert abs(top(p) - top(beds["vacuum"])) < 1e-3


def test_segmented_overlaps_are_separated_not_launched():
    from lbdem.pack import pack
    from lbdem.packing import ParticleSource

    # 8 grains "as segmented": a 2x2x2 cluster overlapping by 4 % of d, resting on the floor
    s = 0.96 * D
    g = np.array([[x, y, z] for x in (0, s) for y in (0, s) for z in (0, s)]) + [1.5 * D, 1.5 * D, 0.5 * D]
    src = ParticleSource([{"kind": "sphere", "radius": D / 2}], np.array([8]), RHO_P,
                         segmented_positions=g, segmented_quaternions=np.tile([1.0, 0, 0, 0], (8, 1)))
    cfg = {"container": {"kind": "box", "size": [4 * D, 4 * D]}, "insertion": {"mode": "as_segmented", "group_size": 8},
           "output": {"interval": 0.002}, "stop": {"t_max": 0.3}}
    p = pack(src, "vacuum", cfg, progress=False)
    sep = p.settings["separation"][0]
    assert sep["initial_overlap"] > 0.03 * D and sep["final_overlap"] < 0.005 * D
    # never launched: no grain ever faster than free fall from the top of the cluster
    vmax = np.nanmax(np.linalg.norm(p.frames["velocity"], axis=2))
    assert vmax < math.sqrt(2 * 9.81 * (s + 0.01 * D))


def test_config_defaults_file_matches_and_unknown_keys_refused():
    from pathlib import Path

    import yaml

    from lbdem.dem.scenes import DEFAULTS, merge_config

    root = Path(__file__).resolve().parents[1]
    assert yaml.safe_load((root / "config/dem_default.yaml").read_text()) == DEFAULTS
    with pytest.raises(ParameterError, match="frction"):
        merge_config({"material": {"frction": 0.5}})


@pytest.mark.slow
def test_cli_pack_voxelise_and_fluid_scene_refusal(tmp_path, capsys):
    from lbdem import cli
    from lbdem.io import read_stack

    spec = tmp_path / "s.yaml"
    spec.write_text("density: 2500\nparticles:\n  - {shape: sphere, diameter: 1.0e-3, count: 10}\n")
    rc = cli.main(["pack", str(spec), "--scene", "vacuum", "--out", str(tmp_path / "p.h5"),
                   "--container", "box", "--size", "4e-3", "4e-3", "--periodic-lateral", "--seed", "2",
                   "--t-max", "2", "--quiet"])
    out = capsys.readouterr().out
    assert rc == 0 and "10 grains, " in out and "max overlap" in out
    rc = cli.main(["voxelise", str(tmp_path / "p.h5"), "--voxel-size", "1e-4", "--out", str(tmp_path / "bed.nc")])
    out = capsys.readouterr().out
    assert rc == 0 and "porosity" in out
    pore = read_stack(tmp_path / "bed.nc", dataset="pore")
    assert pore.dtype == bool and pore.attrs["voxel_size"][0] == pytest.approx(1e-4)
    # --scene offers the registered scenes: `fluid` (lbdem/dem/fluid_scene.py) is offered; a
    # container it cannot map (sides that are no whole number of voxels) is one clear line,
    # exit 2, no file
    rc = cli.main(["pack", str(spec), "--scene", "fluid", "--out", str(tmp_path / "f.h5"), "--quiet",
                   "--container", "box", "--size", "4e-3", "4.05e-3"])
    err = capsys.readouterr().err
    assert rc == 2 and "whole number" in err and err.count("\n") == 1
    assert not (tmp_path / "f.h5").exists()


@pytest.mark.slow
def test_plug_scene_allocates_no_lattice():
    """vacuum and plug never touch the LBM: lbdem.lbm / lbdem.coupling are never imported."""
    import subprocess
    import sys

    code = (
        "import sys, warnings, numpy as np\n"
        "warnings.simplefilter('ignore')\n"
        "from lbdem.pack import pack\n"
        "from lbdem.packing import ParticleSource\n"
        "src = ParticleSource([{'kind': 'sphere', 'radius': 5e-4}], np.array([20]), 2500.0)\n"
        "for scene in ('vacuum', 'plug'):\n"
        "    pack(src, scene, {'container': {'kind': 'box', 'size': [5e-3, 5e-3], 'periodic_lateral': True},\n"
        "                      'insertion': {'mode': 'rain'}, 'stop': {'t_max': 0.002}}, progress=False)\n"
        "print(any(m.startswith(('lbdem.lbm', 'lbdem.coupling')) for m in sys.modules))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split()[-1] == "False"

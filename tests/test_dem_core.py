"""DEM engine core: integration, rotation, time step, stability guard, broad phase.

References: exact rigid-body mechanics (conservation of energy and angular momentum
of a free body), ``../shared/reference/validation.md`` section 6 (time step,
restitution -> damping).  Small systems only; numba compilation is cached.
"""

import math

import numpy as np
import pytest

from lbdem.dem import Container, LevelSetShape, Material, Simulation, SphereShape
from lbdem.dem.bodies import quat_to_matrix
from lbdem.dem.broadphase import brute_force_pairs, build_pairs, pairs_as_array
from lbdem.errors import InputError, ParameterError, StabilityError

D = 1e-3  # grain diameter, m
RHO = 2500.0  # glass, kg/m^3


def _box(h=20e-3, w=10e-3):
    return Container.box((0, 0, 0), (w, w, h))


def _rebound(law, e, gravity=(0.0, 0.0, 0.0), v0=0.5, **mat):
    """Sphere thrown at the floor at v0: return (rebound speed / v0, sim)."""
    sim = Simulation([SphereShape(D / 2)], Material(RHO, law=law, restitution=e, **mat), _box(),
                     gravity=gravity, progress=False, threads=1)
    sim.add([0], [[5e-3, 5e-3, 0.5 * D + 1e-5]], velocities=[[0, 0, -v0]])
    sim.step(int(4 * sim.contact_duration / sim.dt) + 100)
    assert sim.contact_count == 0  # left the floor
    return sim.velocities[0, 2] / v0, sim


@pytest.mark.parametrize("law", ["linear", "hertz"])
@pytest.mark.parametrize("e", [0.5, 0.9])
def test_normal_impact_restitution(law, e):
    ratio, sim = _rebound(law, e)
    assert ratio == pytest.approx(e, rel=0.02)


@pytest.mark.parametrize("law", ["linear", "hertz"])
def test_sphere_dropped_on_floor_rebounds_with_restitution(law):
    # drop from 10 mm under gravity; rebound apex height = e^2 * drop height
    e, h0 = 0.5, 10e-3
    sim = Simulation([SphereShape(D / 2)], Material(RHO, law=law, restitution=e), _box(),
                     progress=False, threads=1)
    z0 = 0.5 * D + h0
    sim.add([0], [[5e-3, 5e-3, z0]])
    g = 9.81
    t_fall = math.sqrt(2 * h0 / g)
    sim.step(int((t_fall + 10 * sim.contact_duration) / sim.dt))
    assert sim.contact_count == 0 and sim.velocities[0, 2] > 0
    z, vz = sim.positions[0, 2], sim.velocities[0, 2]
    h1 = z - 0.5 * D + vz * vz / (2 * g)  # apex above the touching height
    assert math.sqrt(h1 / h0) == pytest.approx(e, rel=0.02)


def test_torque_free_asymmetric_body_conserves_energy_and_angular_momentum():
    shape = LevelSetShape.ellipsoid((3e-3, 2e-3, 1e-3), n_nodes=64)
    assert np.all(np.diff(shape.moments) > 0)  # three distinct moments
    sim = Simulation([shape], Material(RHO, law="linear", stiffness=1e3),
                     Container.periodic((0, 0, 0), (0.05, 0.05, 0.05)), gravity=(0, 0, 0),
                     progress=False, threads=1)
    w = np.array([1.0, 0.3, 2.0])
    w *= 0.01 / sim.dt / np.linalg.norm(w)  # |omega| dt = 0.01
    sim.add([0], [[0.025] * 3], quaternions=[[0.9, 0.1, 0.3, 0.2]], omegas=[w])
    E0, L0 = sim.kinetic_energy(), sim.angular_momentum()
    dE, dL = [], []
    for _ in range(20):
        sim.step(500)  # 1e4 steps in all
        dE.append(sim.kinetic_energy() / E0 - 1)
        dL.append(np.linalg.norm(sim.angular_momentum() - L0) / np.linalg.norm(L0))
    assert max(np.abs(dE)) < 1e-5
    assert max(dL) < 1e-5
    # no drift: the second half does not stray further than the first
    assert abs(np.mean(dE[10:])) < 1e-5
    # the body really tumbles (omega in the body frame changes)
    assert np.linalg.norm(sim.omegas[0] - w) > 0.1 * np.linalg.norm(w)


def test_torque_free_symmetric_top_precesses_at_the_exact_rate():
    # axisymmetric body (I1 = I2 != I3): body-frame omega precesses about the
    # symmetry axis at Omega = (I3 - I1) / I1 * omega_3 (Euler's equations)
    shape = LevelSetShape.ellipsoid((2e-3, 2e-3, 1e-3), n_nodes=64)
    I1, _, I3 = shape.moments
    sim = Simulation([shape], Material(RHO, law="linear", stiffness=1e3),
                     Container.periodic((0, 0, 0), (0.05, 0.05, 0.05)), gravity=(0, 0, 0),
                     progress=False, threads=1)
    w = np.array([0.2, 0.0, 1.0]) * 0.005 / sim.dt
    sim.add([0], [[0.025] * 3], omegas=[w])
    n = 2000
    sim.step(n)
    R = quat_to_matrix(sim.quaternions[0])
    wb = R.T @ sim.omegas[0]
    angle = math.atan2(wb[1], wb[0])
    expected = (I3 - I1) / I1 * w[2] * n * sim.dt  # Euler: (w1 + i w2) turns at +Omega
    expected = (expected + math.pi) % (2 * math.pi) - math.pi
    assert angle == pytest.approx(expected, abs=1e-4)


def test_free_flight_is_exact_under_gravity():
    sim = Simulation([SphereShape(D / 2)], Material(RHO, law="linear"), _box(h=0.5),
                     progress=False, threads=1)
    sim.add([0], [[5e-3, 5e-3, 0.4]], velocities=[[0.01, 0.0, 0.2]])
    n = 3000
    sim.step(n)
    t = n * sim.dt
    assert sim.positions[0, 0] == pytest.approx(5e-3 + 0.01 * t, rel=1e-12)
    assert sim.positions[0, 2] == pytest.approx(0.4 + 0.2 * t - 0.5 * 9.81 * t * t, rel=1e-10)
    assert sim.velocities[0, 2] == pytest.approx(0.2 - 9.81 * t, rel=1e-10)


def test_time_step_from_stiffness_and_refusal():
    mat = Material(RHO, law="linear", stiffness=100.0)
    sim = Simulation([SphereShape(D / 2)], mat, _box(), progress=False)
    m = RHO * math.pi / 6 * D**3
    t_c = math.pi * math.sqrt(0.5 * m / 100.0)
    assert sim.contact_duration == pytest.approx(t_c, rel=1e-12)
    assert sim.dt == pytest.approx(0.05 * t_c, rel=1e-12)
    assert sim.dt_critical == pytest.approx(0.2 * t_c, rel=1e-12)
    with pytest.raises(ParameterError, match="dt_critical"):
        Simulation([SphereShape(D / 2)], mat, _box(), dt=2 * sim.dt_critical, progress=False)
    # Hertz: bounded by the Rayleigh time as well
    hz = Simulation([SphereShape(D / 2)], Material(RHO, youngs_modulus=1e9), _box(), progress=False)
    assert hz.dt <= 0.2 * hz.rayleigh_time * (1 + 1e-12)
    with pytest.raises(ParameterError, match="stable limit"):
        Simulation([SphereShape(D / 2)], Material(RHO, youngs_modulus=1e9), _box(),
                   dt=1.01 * hz.dt_critical, progress=False)


def test_time_step_of_elongated_bodies_resolves_central_and_lever_contacts():
    # dt = min(0.05 t_c(central), 0.1 t_c(worst lever)); the worst-case (tip) impact of a
    # 4:1 ellipsoid still rebounds close to the set restitution at that step
    e = 0.5
    ell = LevelSetShape.ellipsoid((0.8e-3, 0.2e-3, 0.2e-3), n_nodes=800)
    mat = Material(RHO, law="linear", stiffness=100.0, restitution=e)
    sim = Simulation([ell], mat, Container.box((0, 0, 0), (0.01, 0.01, 0.02)), gravity=(0, 0, 0),
                     progress=False, threads=1)
    m = RHO * ell.volume
    assert sim.contact_duration_central == pytest.approx(math.pi * math.sqrt(0.5 * m / 100.0), rel=1e-12)
    assert sim.contact_duration < 0.6 * sim.contact_duration_central  # rotation shortens it
    assert sim.dt == pytest.approx(min(0.05 * sim.contact_duration_central, 0.1 * sim.contact_duration),
                                   rel=1e-12)
    assert sim.dt > 0.05 * sim.contact_duration  # larger than the old rule
    # flat impact (central contact): restitution within 2 %
    sim.add([0], [[5e-3, 5e-3, 0.2e-3 + 1e-6]], velocities=[[0, 0, -0.1]])
    sim.step(int(4 * sim.contact_duration_central / sim.dt) + 50)
    assert sim.contact_count == 0
    assert sim.velocities[0, 2] / 0.1 == pytest.approx(e, rel=0.02)


def test_default_stiffness_from_bed_load():
    # k_n = 3.6 rho g H d^2 / (0.004 d)
    sim = Simulation([SphereShape(D / 2)], Material(RHO, law="linear"), _box(h=20e-3), progress=False)
    assert sim.stiffness == pytest.approx(3.6 * RHO * 9.81 * 20e-3 * D * D / (0.004 * D), rel=1e-12)
    sim2 = Simulation([SphereShape(D / 2)], Material(RHO, law="linear"), _box(h=20e-3), bed_height=5e-3,
                      progress=False)
    assert sim2.stiffness == pytest.approx(sim.stiffness / 4, rel=1e-12)


def test_energy_growth_raises_stability_error():
    # dt three times beyond the single-contact limit 2 sqrt(m/k): the resting contact
    # oscillates with growing amplitude; the guard must stop it, naming dt and k_n
    mat = Material(RHO, law="linear", stiffness=100.0, restitution=0.95)
    m = RHO * math.pi / 6 * D**3
    dt = 3 * 2 * math.sqrt(m / 100.0)
    sim = Simulation([SphereShape(D / 2)], mat, _box(), dt=dt, allow_unstable_dt=True,
                     check_interval=20, progress=False, threads=1)
    sim.add([0], [[5e-3, 5e-3, 0.5 * D - 1e-6]])
    with pytest.raises(StabilityError, match=r"dt=.*k_n=100 N/m"):
        sim.step(2000)


def _sphere_layer(n=16, **kw):
    """n spheres resting on the floor of a box, after settling a little."""
    sim = Simulation([SphereShape(D / 2)], Material(RHO, law="hertz", restitution=0.5, friction=0.3), _box(),
                     progress=False, threads=1, **kw)
    k = np.arange(n)
    sim.add(np.zeros(n, np.int64), np.column_stack([2e-3 + 1.5 * D * (k % 4), 2e-3 + 1.5 * D * (k // 4),
                                                    np.full(n, 0.5 * D + 1e-5)]))
    sim.step(100)
    return sim


def test_nan_from_the_external_force_stops_at_that_step_naming_the_body():
    # an external force model that returns NaN for body 7 from step 301 on: the
    # run stops at step 301 before it enters the state, naming the body and the model
    sim = _sphere_layer()
    m = float(sim.masses[0])

    def drag(s):
        F = np.zeros((s.n, 3))
        F[:, 2] = 0.1 * m
        if s.stats["steps"] >= 300:
            F[7, 0] = np.nan
        return F, None

    sim.external = drag
    with pytest.raises(StabilityError, match=r"NaN/Inf at step 301 .*body 7 .*external force model .*drag"):
        sim.run(max_time=1.0)
    assert sim.stats["steps"] == 300
    assert np.all(np.isfinite(sim.positions)) and np.all(np.isfinite(sim.velocities))


def test_nan_injected_into_the_state_stops_at_the_next_step_naming_the_body():
    sim = _sphere_layer(check_interval=10_000)  # the energy check never runs: the per-step guard must
    v = sim.velocities.copy()
    v[3, 2] = np.nan
    sim.velocities = v
    with pytest.raises(StabilityError, match=r"NaN/Inf at step 101 .*body 3 .*1 of 16 bodies.*velocity"
                                             r".*likely cause: "):
        sim.step(500)
    assert sim.stats["steps"] == 100  # the interrupted chunk is not counted as done


def test_too_large_time_step_stops_with_a_stability_error_naming_dt():
    # a sphere squeezed between floor and lid with dt = 20 x the stable limit: the
    # oscillation grows without bound; with the energy check switched off the per-step
    # NaN/Inf guard stops it and names the time step as the cause
    mat = Material(RHO, law="linear", stiffness=1e3, restitution=0.9)
    cont = Container.cylinder((5e-3, 5e-3), 2e-3, 0.0, z_top=D - 2e-6)
    probe = Simulation([SphereShape(D / 2)], mat, cont, progress=False)
    sim = Simulation([SphereShape(D / 2)], mat, cont, dt=20 * probe.dt_critical, allow_unstable_dt=True,
                     check_interval=10**9, progress=False, threads=1)
    sim.add([0], [[5e-3, 5e-3, 0.5 * D - 1e-6]])
    with pytest.raises(StabilityError, match=r"NaN/Inf at step \d+ .*body 0 .*time step too large .*dt_critical"):
        sim.run(max_time=1000 * sim.dt, until_rest=False)
    assert sim.stats["steps"] < 1000


def test_nan_during_lbdem_pack_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys, monkeypatch):
    # a NaN appearing mid-run (injected into one velocity after 500 steps) ends `lbdem
    # pack` with one error line naming the step and the body, exit 2, and no file
    from lbdem import cli

    step = Simulation.step

    def poisoned(self, n=1):
        if self.stats["steps"] >= 500 and np.all(np.isfinite(self._v)) and self.n > 4:
            self._v[4, 0] = np.nan
        return step(self, n)

    monkeypatch.setattr(Simulation, "step", poisoned)
    spec = tmp_path / "s.yaml"
    spec.write_text("density: 2500\nparticles:\n  - {shape: sphere, diameter: 1.0e-3, count: 10}\n")
    rc = cli.main(["pack", str(spec), "--scene", "vacuum", "--out", str(tmp_path / "p.h5"),
                   "--container", "box", "--size", "4e-3", "4e-3", "--periodic-lateral", "--seed", "2",
                   "--t-max", "2", "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and "NaN/Inf at step" in err[0] and "body 4 " in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.yaml"]  # no packing, no partial file


def test_initial_overlap_released_at_bounded_speed():
    # two spheres overlapping by 30 % of d at rest: they separate at no more than
    # delta_cap sqrt(k_n / m*) / 2 with delta_cap = 0.02 d (module contact docstring)
    k = 200.0
    sim = Simulation([SphereShape(D / 2)], Material(RHO, law="linear", stiffness=k, restitution=0.9),
                     Container.periodic((0, 0, 0), (0.02, 0.02, 0.02)), gravity=(0, 0, 0),
                     progress=False, threads=1)
    sim.add([0, 0], [[0.01, 0.01, 0.01], [0.01 + 0.7 * D, 0.01, 0.01]])
    m_eff = 0.5 * RHO * math.pi / 6 * D**3
    bound = 0.02 * D * math.sqrt(k / m_eff) / 2
    vmax = 0.0
    for _ in range(200):
        sim.step(50)
        vmax = max(vmax, sim.max_speed())
    rel = np.linalg.norm(sim.velocities[1] - sim.velocities[0])
    assert sim.contact_count == 0  # separated
    assert 2 * vmax <= bound * 1.05
    # launched with the stored elastic energy it would have reached 0.3 d sqrt(k/m*)
    assert rel < 0.1 * 0.3 * D * math.sqrt(k / m_eff)


@pytest.mark.parametrize("periodic", [(False, False, False), (True, True, False), (True, True, True)])
def test_broad_phase_matches_brute_force(periodic):
    rng = np.random.default_rng(42)
    N = 1500
    L = np.array([0.02, 0.015, 0.03])
    x = rng.random((N, 3)) * L
    bound = rng.uniform(0.2e-3, 0.8e-3, N)
    skin = 0.1e-3
    per = np.array(periodic, np.int32)
    start, pj = build_pairs(x, bound, skin, np.zeros(3), L, per)
    got = pairs_as_array(start, pj)
    ref = brute_force_pairs(x, bound, skin, L, per)
    assert len(ref) > 300
    got = got[np.lexsort((got[:, 1], got[:, 0]))]
    np.testing.assert_array_equal(got, ref)
    # rows are sorted (history lookup relies on it)
    for i in range(N):
        assert np.all(np.diff(pj[start[i]:start[i + 1]]) > 0)


def test_periodic_box_too_small_is_refused():
    with pytest.raises(ParameterError, match="periodic box length"):
        Simulation([SphereShape(D / 2)], Material(RHO, law="linear"),
                   Container.periodic((0, 0, 0), (2 * D, 10 * D, 10 * D)), progress=False)


def test_settled_bed_overlap_below_half_percent_and_rest():
    # 150 spheres rained into a 6 d x 6 d box with the default (linear) stiffness
    rng = np.random.default_rng(3)
    n, w = 150, 6 * D
    g = np.stack(np.meshgrid(np.arange(5), np.arange(5), np.arange(6), indexing="ij"), -1).reshape(-1, 3)
    pos = (g + 0.5) * 1.2 * D + rng.uniform(-0.05, 0.05, g.shape) * D
    pos[:, 2] += 1 * D
    H = n * (math.pi / 6 * D**3) / (0.6 * w * w)
    sim = Simulation([SphereShape(D / 2)], Material(RHO, law="linear", friction=0.3), _box(h=12 * D, w=w),
                     bed_height=H, progress=False, threads=1)
    sim.add(np.zeros(n, int), pos)
    out = sim.run(max_time=1.0)
    assert out["reason"] == "rest"
    assert out["max_overlap_ratio"] < 0.005
    assert np.all(sim.positions[:, 2] > 0.5 * D * 0.99)
    assert np.all(sim.positions[:, :2] > 0) and np.all(sim.positions[:, :2] < w)
    # forces balance the weight at rest: floor carries everything
    assert sim.forces[:, 2].sum() == pytest.approx(0.0, abs=1e-3 * sim.masses.sum() * 9.81)


def test_add_in_groups_keeps_history_and_indices():
    sim = Simulation([SphereShape(D / 2)], Material(RHO, law="linear", friction=0.5), _box(),
                     progress=False, threads=1)
    a = sim.add([0, 0], [[3e-3, 5e-3, 0.5 * D], [5e-3, 5e-3, 0.5 * D]])
    sim.step(200)
    b = sim.add([0], [[7e-3, 5e-3, 3 * D]])
    assert list(a) == [0, 1] and list(b) == [2]
    sim.step(200)
    assert sim.n == 3 and sim.positions.shape == (3, 3)


def test_body_grid_of_a_small_sphere_holds_its_volume():
    """Session 8 (issue 13): the body grid is shifted so that its trilinear solid holds
    the grain's volume; two trilinear passes (resampling, then the contact search) left a
    sphere of radius 4 voxels with ~0.93 of 4/3 pi R^3.  Reference: the exact ball."""
    from lbdem.grains import trilinear_volume

    h, R, n = 1e-4, 4e-4, 20
    c = np.array([1.0e-3, 1.0e-3, 1.0e-3]) + 0.3 * h
    origin = c - (n // 2) * h
    zz, yy, xx = np.meshgrid(*(origin[k] + h * np.arange(n) for k in (2, 1, 0)), indexing="ij")
    sdf_lab = (np.sqrt((xx - c[0]) ** 2 + (yy - c[1]) ** 2 + (zz - c[2]) ** 2) - R).astype(np.float32)
    ref = LevelSetShape.ellipsoid(np.array([R, R, R]), spacing=h, n_nodes=200)
    V = 4.0 / 3.0 * np.pi * R**3
    grain = {"mask": sdf_lab < 0, "sdf": sdf_lab, "origin": origin, "spacing": np.array([h, h, h]),
             "nodes": ref.nodes, "volume": V, "centroid": c, "moments": ref.moments,
             "orientation": np.array([1.0, 0.0, 0.0, 0.0])}
    shape = LevelSetShape.from_library_grain(grain)
    hb = float(shape.spacing[0])
    v_body = trilinear_volume(np.asarray(shape.sdf, float)) * hb**3
    assert abs(v_body / V - 1) < 0.005, v_body / V
    # the shift is a small constant: the body sdf stays within 0.15 voxel of the true distance
    nz, ny, nx = shape.sdf.shape
    zz, yy, xx = np.meshgrid(*(shape.origin[k] + shape.spacing[2 - k] * np.arange(m)
                               for k, m in zip((2, 1, 0), (nz, ny, nx))), indexing="ij")
    exact = np.sqrt(xx**2 + yy**2 + zz**2) - R
    near = np.abs(exact) < 2 * hb
    assert np.max(np.abs(shape.sdf[near] - exact[near])) < 0.15 * hb


def test_library_grain_resampled_into_body_frame():
    # an ellipsoid stored in the lab frame (rotated, off-centre) as library.h5 does
    a = np.array([1.2e-3, 0.8e-3, 0.5e-3])
    q = np.array([0.8, 0.2, -0.4, 0.3])
    q /= np.linalg.norm(q)
    R = quat_to_matrix(q)
    c = np.array([3e-3, 2e-3, 4e-3])
    h = 0.05e-3
    n = 60
    origin = c - (n // 2) * h  # lab (x, y, z) of voxel [0,0,0]
    zz, yy, xx = np.meshgrid(*(origin[k] + h * np.arange(n) for k in (2, 1, 0)), indexing="ij")
    P = np.stack([xx, yy, zz], -1) - c
    B = P @ R  # body coordinates (R^T p)
    ref = LevelSetShape.ellipsoid(a, spacing=h, n_nodes=300)

    def ell(X, Y, Z):
        k0 = np.sqrt((X / a[0]) ** 2 + (Y / a[1]) ** 2 + (Z / a[2]) ** 2)
        k1 = np.sqrt((X / a[0] ** 2) ** 2 + (Y / a[1] ** 2) ** 2 + (Z / a[2] ** 2) ** 2)
        return k0 * (k0 - 1) / np.maximum(k1, 1e-30)

    sdf_lab = ell(B[..., 0], B[..., 1], B[..., 2]).astype(np.float32)
    grain = {"mask": sdf_lab < 0, "sdf": sdf_lab, "origin": origin, "spacing": np.array([h, h, h]),
             "nodes": ref.nodes, "volume": ref.volume, "centroid": c, "moments": ref.moments,
             "orientation": q}
    shape = LevelSetShape.from_library_grain(grain)
    # body-frame sdf matches the analytic ellipsoid near the surface
    nz, ny, nx = shape.sdf.shape
    zz, yy, xx = np.meshgrid(*(shape.origin[k] + shape.spacing[2 - k] * np.arange(m)
                               for k, m in zip((2, 1, 0), (nz, ny, nx))), indexing="ij")
    exact = ell(xx, yy, zz)
    near = np.abs(exact) < 2 * h
    assert np.max(np.abs(shape.sdf[near] - exact[near])) < 0.2 * h
    # wrong units for the moments are caught
    bad = dict(grain, moments=ref.moments * RHO)
    with pytest.raises(InputError, match="moments"):
        LevelSetShape.from_library_grain(bad)


def _slab_grain(thick, h=1.0e-5, scale=1.0):
    """Library-grain record of a box 8 h x 6 h x ``thick`` (exact sdf on a grid of h)."""
    a = np.array([8 * h, 6 * h, thick]) / 2  # half extents x, y, z
    n = np.ceil(2 * a / h).astype(int) + 7
    org = -((n - 1) / 2) * h  # (x, y, z) of voxel 0
    zs, ys, xs = (org[2] + h * np.arange(n[2]), org[1] + h * np.arange(n[1]), org[0] + h * np.arange(n[0]))
    Z, Y, X = np.meshgrid(zs, ys, xs, indexing="ij")
    q = np.stack([np.abs(X) - a[0], np.abs(Y) - a[1], np.abs(Z) - a[2]])
    sdf = np.linalg.norm(np.maximum(q, 0), axis=0) + np.minimum(q.max(axis=0), 0)
    rng = np.random.default_rng(0)
    p = rng.uniform(-1, 1, (400, 3)) * a
    k = rng.integers(0, 3, 400)
    p[np.arange(400), k] = np.sign(p[np.arange(400), k]) * a[k]  # on the faces
    V = float(np.prod(2 * a))
    lx, ly, lz = 2 * a
    mom = np.sort([V / 12 * (ly**2 + lz**2), V / 12 * (lx**2 + lz**2), V / 12 * (lx**2 + ly**2)])
    # principal axes ascending: x (longest) first, then y, then z (thinnest) -> identity order
    return {"sdf": sdf, "origin": np.array([org[2], org[1], org[0]]), "spacing": np.array([h, h, h]),
            "nodes": p, "volume": V, "centroid": np.zeros(3), "moments": scale * mom,
            "orientation": np.array([1.0, 0, 0, 0])}


def test_library_grain_moment_check_allows_thin_slivers_and_refuses_unit_errors():
    """A border-cut sliver 2.5 voxels thick (sand-300 libraries hold ~3 % of them) is
    undersampled by the body grid: it must still load; moments off by 10x (a unit slip)
    are refused in one line."""
    from lbdem.dem.bodies import LevelSetShape
    from lbdem.errors import InputError

    h = 1.0e-5
    for thick in (2.5 * h, 6 * h):
        s = LevelSetShape.from_library_grain(_slab_grain(thick, h))
        assert s.volume == pytest.approx(8 * 6 * thick / h * h**3)
    with pytest.raises(InputError, match="disagree with the grain's sdf"):
        LevelSetShape.from_library_grain(_slab_grain(6 * h, h, scale=10.0))
    with pytest.raises(InputError, match="disagree with the grain's sdf"):
        LevelSetShape.from_library_grain(_slab_grain(2.5 * h, h, scale=10.0))

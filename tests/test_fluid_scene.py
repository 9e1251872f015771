"""``lbdem pack --scene fluid``: grains settling in the LBM fluid (lbdem/dem/fluid_scene.py).

Small sizes: ten spheres of 2 mm (density 2500) in a 5 d x 5 d laterally periodic box
of a viscous fluid (0.05 Pa s; unbounded Schiller-Naumann terminal speed 52 mm/s,
Re 2), 6 voxels per diameter (the default is 10; coarse for the test's time).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

D = 2e-3
RHO_P = 2500.0
RHO_F = 1000.0
MU = 0.05
CFG = {"container": {"kind": "box", "size": [5 * D, 5 * D], "periodic_lateral": True},
       "insertion": {"group_size": 10}, "output": {"interval": 0.01},
       "fluid": {"density": RHO_F, "viscosity": MU, "voxels_per_diameter": 6}}


def _source(n=10):
    from lbdem.packing import ParticleSource

    return ParticleSource([{"kind": "sphere", "radius": D / 2}], np.array([n]), RHO_P)


def _pour(scene, t_max):
    from lbdem.pack import pack

    cfg = {**CFG, "stop": {"t_max": t_max}}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return pack(_source(), scene, cfg, seed=3, progress=False)


def _arrival(p, level=0.75):
    """Time at which the grains' mean height first falls below ``level`` d."""
    f = p.frames
    z = np.nanmean(f["position"][:, :, 2], axis=1) / D
    i = np.flatnonzero((f["count"] == 10) & (z < level))
    return float(f["time"][i[0]]) if i.size else math.inf


@pytest.fixture(scope="module")
def pours():
    return _pour("vacuum", 1.0), _pour("fluid", 1.0)


@pytest.mark.slow
def test_fluid_pour_settles_more_slowly_than_vacuum_and_stays_in_the_container(pours):
    from lbdem.dem.drag import terminal_velocity

    vac, flu = pours
    s = flu.settings
    assert s["scene"] == "fluid" and flu.n_particles == 10 and s["groups"] == 1
    f = s["fluid"]
    # lattice only for the container (5 d wide, 6 voxels per d) and the height the grains reach
    # (highest grain top + the margin, at most the nominal top; tests/test_fluid_scene_lattice.py)
    assert f["lattice"][0] == f["lattice"][1] == 30
    assert f["lattice_max"][2] * f["voxel_size"] <= s["container"]["hi"][2] + f["voxel_size"]
    assert f["lattice"][2] * f["voxel_size"] >= flu.position[:, 2].max() + D / 2 + f["height_margin_m"] - 1e-12
    assert f["dem_substeps"] >= 1 and 0.5 < f["tau"] <= 1.0
    assert f["lb_steps"] > 100 and f["mach_max"] < 0.15
    # inside the container, on the floor
    c = s["container"]
    assert np.all(flu.position[:, 2] > 0.45 * D) and np.all(flu.position[:, 2] < c["hi"][2])
    assert np.all(np.isfinite(flu.position))
    # slower than the vacuum pour: the fluid's drag on the way down
    t_vac, t_flu = _arrival(vac), _arrival(flu)
    assert t_vac < 0.12 and t_flu > 1.5 * t_vac, (t_vac, t_flu)
    # the descent in the fluid is slower than the unbounded terminal speed (hindered by the
    # group's return flow and the box); in vacuum it is faster
    ut = terminal_velocity(RHO_P, RHO_F, MU, D)
    for p, faster in ((vac, True), (flu, False)):
        fr = p.frames
        z = np.nanmean(fr["position"][:, :, 2], axis=1)
        v = -np.diff(z) / np.diff(fr["time"])
        assert (v.max() > ut) == faster, (p.settings["scene"], v.max(), ut)
    # the time split is reported, counted to the end of the run (it was refreshed only every
    # 200 LB steps: the last steps were missing and the DEM share could come out negative)
    assert f["time_fluid_s"] > 0 and f["time_coupling_s"] >= 0 and f["time_dem_s"] >= 0
    assert f["lb_steps"] == pytest.approx(flu.time / f["dt_lb"], abs=2)
    split = f["time_fluid_s"] + f["time_coupling_s"] + f["time_dem_s"]
    assert split <= s["wall_time_run_s"] * (1 + 1e-6)


@pytest.mark.slow
def test_fluid_pour_ends_at_rest_with_small_overlap(pours):
    # (failed before engine commit 2d84f81: the force near contact pressed the grains into
    # the floor by 0.55 % d and the top grain never stopped)
    _, flu = pours
    s = flu.settings
    assert s["stop_reason"] == "at rest" and flu.time < 1.0
    assert s["final_max_overlap_over_d"] < 0.005  # the DEM's settled-bed limit (issue 5)
    assert np.all(flu.position[:, 2] > 0.5 * D * (1 - 0.005))
    v = np.linalg.norm(flu.velocity, axis=1)
    assert v.max() < 0.05 * math.sqrt(9.81 * D)  # the stop criterion's speed


def test_fluid_scene_refuses_what_it_cannot_map():
    from lbdem.errors import ParameterError
    from lbdem.pack import pack

    with pytest.raises(ParameterError, match="whole number of voxels"):
        pack(_source(), "fluid", {**CFG, "container": {"kind": "box", "size": [5 * D, 5.05 * D]}}, progress=False)
    with pytest.raises(ParameterError, match="fluid.viscosity"):
        pack(_source(), "fluid", {**CFG, "fluid": {"viscosity": -1.0}}, progress=False)


def test_lb_steps_run_on_the_fluid_threads_not_the_dems(monkeypatch):
    """The LB step is called from inside the DEM step; with the DEM at one thread (its
    ``threads: auto`` on small beds) the lattice still runs on ``fluid.threads`` (before this
    the sweep of the 320-grain sand pack ran on one thread whatever NUMBA_NUM_THREADS said)."""
    import numba

    from lbdem.coupling.engine import CoupledSimulation
    from lbdem.errors import ParameterError
    from lbdem.pack import pack

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs NUMBA_NUM_THREADS >= 2")
    seen = []
    step = CoupledSimulation.step

    def spy(self, n=1):
        seen.append(numba.get_num_threads())
        return step(self, n)

    monkeypatch.setattr(CoupledSimulation, "step", spy)
    cfg = {**CFG, "threads": 1, "stop": {"t_max": 0.002}, "fluid": {**CFG["fluid"], "threads": 2}}
    pk = pack(_source(), "fluid", cfg, progress=False)
    assert seen and set(seen) == {2}
    assert pk.settings["fluid"]["lb_threads_max"] == 2  # reported in packing.h5
    with pytest.raises(ParameterError, match="fluid.threads"):
        pack(_source(), "fluid", {**CFG, "fluid": {**CFG["fluid"], "threads": 0}}, progress=False)


def test_fluid_pour_is_bitwise_the_same_at_one_and_two_lb_threads(monkeypatch):
    """The thread count of the LB steps changes the cost, not the trajectory (the engine's
    serial threshold lowered so that this small lattice runs its kernels in parallel)."""
    import numba

    from lbdem.coupling.engine import CoupledSimulation
    from lbdem.pack import pack

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs NUMBA_NUM_THREADS >= 2")
    init = CoupledSimulation.__init__

    def parallel_init(self, *a, **k):
        init(self, *a, **k)
        self.serial_below = 0

    monkeypatch.setattr(CoupledSimulation, "__init__", parallel_init)
    runs = []
    for n in (1, 2):
        cfg = {**CFG, "threads": 1, "stop": {"t_max": 0.03}, "fluid": {**CFG["fluid"], "threads": n}}
        runs.append(pack(_source(), "fluid", cfg, seed=3, progress=False))
    assert runs[1].settings["fluid"]["lb_threads_max"] == 2
    np.testing.assert_array_equal(runs[0].position, runs[1].position)
    np.testing.assert_array_equal(runs[0].velocity, runs[1].velocity)
    assert np.abs(runs[0].velocity).max() > 0.0  # the grains moved: a real comparison


@pytest.mark.slow
def test_fluid_pour_in_a_cylinder_stays_inside_and_settles_more_slowly():
    """A cylinder container is a static wall of the lattice (its bounding box, the nodes outside
    the cylinder solid): ten spheres in a 5 d cylinder end at rest inside it, on the floor,
    with the DEM's overlap limit, later than in vacuum."""
    from lbdem.pack import pack

    cfg = {**CFG, "container": {"kind": "cylinder", "diameter": 5 * D}, "stop": {"t_max": 1.0}}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        vac = pack(_source(), "vacuum", cfg, seed=3, progress=False)
        flu = pack(_source(), "fluid", cfg, seed=3, progress=False)
    s = flu.settings
    assert s["fluid"]["lattice"][:2] == [30, 30]  # the cylinder's bounding box, 6 voxels per d
    assert s["stop_reason"] == "at rest" and s["final_max_overlap_over_d"] < 0.005
    c = s["container"]
    r = np.hypot(flu.position[:, 0] - c["centre"][0], flu.position[:, 1] - c["centre"][1])
    assert np.all(r + D / 2 <= c["radius"] * (1 + 0.005))
    assert np.all(flu.position[:, 2] > 0.5 * D * (1 - 0.005))
    t_vac, t_flu = _arrival(vac), _arrival(flu)
    assert t_vac < 0.12 and t_flu > 1.5 * t_vac, (t_vac, t_flu)


def test_library_grains_are_mapped_by_their_level_sets_and_feel_the_fluid(tmp_path):
    """Ellipsoidal library grains (a one-grain library, drawn four times) in the fluid
    scene: the engine maps them by their level sets and they fall more slowly than in
    vacuum over the same time."""
    from ellipsoid_library import write_ellipsoid_library

    from lbdem.dem.sources import read_source
    from lbdem.pack import pack

    write_ellipsoid_library(tmp_path / "lib.h5", [1.2e-3, 1.0e-3, 0.9e-3], 0.15e-3, 5e-3, n_nodes=300)
    src = read_source(tmp_path / "lib.h5", density=RHO_P, count=4)
    d = src.mean_diameter()
    cfg = {"container": {"kind": "box", "size": [5 * d, 5 * d], "periodic_lateral": True},
           "insertion": {"group_size": 10}, "output": {"interval": 0.005}, "stop": {"t_max": 0.04},
           "fluid": {"density": RHO_F, "viscosity": 0.02, "voxels_per_diameter": 6}}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        flu = pack(src, "fluid", cfg, seed=1, progress=False)
        vac = pack(src, "vacuum", cfg, seed=1, progress=False)
    f = flu.settings["fluid"]
    assert flu.n_particles == 4 and f["lb_steps"] > 50 and f["mach_max"] < 0.15
    assert f["voxels_per_diameter"] == pytest.approx(6.0, rel=0.05)
    drop_f = flu.frames["position"][0, :, 2] - flu.position[:, 2]
    drop_v = vac.frames["position"][0, :, 2] - vac.position[:, 2]
    assert np.all(np.isfinite(flu.position)) and np.all(drop_f > 0)
    assert drop_f.mean() < 0.8 * drop_v.mean(), (drop_f.mean(), drop_v.mean())


@pytest.mark.slow
def test_fluid_pour_resumes_with_its_lattice(tmp_path):
    """A fluid-scene packing checkpoint holds the lattice: resumed at t = 0.06 s (grains
    falling through the fluid), the run continues as the uninterrupted one (positions at
    t = 0.1 s within 1e-4 d; only the contacts' tangential springs are not kept, and the
    grains are not yet in contact), whereas restarting the fluid from rest would not
    (the grains then fall faster: checked on the same run with the lattice zeroed)."""
    import h5py

    from lbdem.pack import pack

    def run(t_max, **ck):
        cfg = {**CFG, "stop": {"t_max": t_max}}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return pack(_source(), "fluid", cfg, seed=3, progress=False, **ck)

    full = run(0.1)
    ck = tmp_path / "p.h5.ckpt.h5"
    run(0.06, checkpoint=ck, checkpoint_every=1e-9)  # the last checkpoint stays (the library keeps it)
    with h5py.File(ck) as f:
        assert "engine" in f["forces"] and f["forces"]["engine"]["f"].size > 0
        t_ck = __import__("json").loads(f.attrs["state"])["time"]
        sweep_ck = __import__("json").loads(f["forces"].attrs["time_fluid_phases"])["lb_sweep"]
    assert 0.04 < t_ck <= 0.06
    res = run(0.1, checkpoint=ck, resume=True)
    # the time split continues from the checkpoint's (it covers the whole pour)
    assert res.settings["fluid"]["time_fluid_phases_s"]["lb_sweep"] > sweep_ck > 0
    dz = np.abs(res.position - full.position).max() / D
    assert dz < 1e-4, dz
    # the control: the same checkpoint with the fluid restarted at rest gives another fall
    from lbdem.coupling.engine import CoupledSimulation

    orig = CoupledSimulation.load_state_dict

    def fluid_at_rest(self, d):
        orig(self, {**d, "f": self.f.copy()})  # the freshly built engine's populations: at rest

    mp = pytest.MonkeyPatch()
    mp.setattr(CoupledSimulation, "load_state_dict", fluid_at_rest)
    try:
        still = run(0.1, checkpoint=ck, resume=True)
    finally:
        mp.undo()
    ds = np.abs(still.position - full.position).max() / D
    print(f"resumed: {dz:.3g} d, fluid at rest: {ds:.3g} d")
    assert ds > 100 * max(dz, 1e-7), (dz, ds)


# ----------------------------------------------------------------------------- water (issue 10)
WATER_D = 1e-3  # 1 mm glass spheres in water (Re ~150 at the terminal speed 0.146 m/s)


def _water_pour(scene, fluid=None, t_max=0.6):
    from lbdem.pack import pack
    from lbdem.packing import ParticleSource

    src = ParticleSource([{"kind": "sphere", "radius": WATER_D / 2}], np.array([10]), 2500.0)
    cfg = {"container": {"kind": "box", "size": [4 * WATER_D, 4 * WATER_D], "periodic_lateral": True},
           "insertion": {"group_size": 10}, "output": {"interval": 0.005}, "stop": {"t_max": t_max},
           **({} if fluid is None else {"fluid": fluid})}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return pack(src, scene, cfg, seed=3, progress=False)


def test_water_at_the_defaults_is_refused_with_one_line():
    """Water at the defaults (10 voxels per d, automatic tau): tau 0.506 at lattice Mach 0.05
    is below the scene's stable 0.515 and the next whole number of DEM steps above it gives
    Mach 0.153 at the terminal speed: one ParameterError naming what to change.  (Before
    issue 10's fixes this pour ran and tripped the particle-speed guard at t = 0.026 s: the
    refill defect of tests/test_coupling_refill.py; after the refill fix it fell, then grew
    a coupled mode with the grains at rest and stopped on the Mach guard at t = 0.075 s.)"""
    from lbdem.errors import ParameterError

    with pytest.raises(ParameterError, match=r"below the scene's stable 0\.515.*voxels_per_diameter >= \d+") as e:
        _water_pour("fluid", t_max=0.01)
    assert "\n" not in str(e.value)


@pytest.mark.slow
def test_water_pour_at_tau_052_settles_more_slowly_than_in_vacuum_and_comes_to_rest():
    """Ten 1 mm glass spheres in water, 10 voxels per d, fluid.tau 0.52 (0.518 as three DEM
    steps per LB step): the pour comes to rest in the box with the DEM's overlap limit
    (measured at t = 0.47 s; the vacuum pour, restitution 0.5, still bounces at 0.6 s), its
    grains descend more slowly than in vacuum (half of the mean drop reached > 1.5 x later)
    and never faster than the unbounded terminal speed."""
    vac = _water_pour("vacuum")
    flu = _water_pour("fluid", {"tau": 0.52})
    s = flu.settings
    f = s["fluid"]
    assert f["dem_substeps"] == 3 and f["tau"] == pytest.approx(0.518, abs=1e-3)
    assert s["stop_reason"] == "at rest" and s["final_max_overlap_over_d"] < 0.005
    assert f["mach_max"] < 0.15 and np.all(flu.position[:, 2] > 0.5 * WATER_D * (1 - 0.005))

    def half_drop_time(p):
        fr = p.frames
        z = np.nanmean(fr["position"][:, :, 2], axis=1)
        ok = fr["count"] == 10
        z0, z1 = z[ok][0], np.nanmean(p.position[:, 2])
        return float(fr["time"][np.flatnonzero(ok & (z < 0.5 * (z0 + z1)))[0]])

    t_vac, t_flu = half_drop_time(vac), half_drop_time(flu)
    print(f"half drop: vacuum {t_vac:.4f} s, fluid {t_flu:.4f} s; fluid at rest at {flu.time:.3f} s, "
          f"vacuum {vac.settings['stop_reason']} at {vac.time:.3f} s")
    assert t_flu > 1.5 * t_vac, (t_flu, t_vac)
    fr = flu.frames
    z = np.nanmean(fr["position"][:, :, 2], axis=1)
    assert (-np.diff(z) / np.diff(fr["time"])).max() < f["expected_speed_m_s"]

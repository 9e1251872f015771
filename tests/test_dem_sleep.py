"""Sleeping grains (lbdem.dem.sleep): held fixed exactly, felt as fixed bodies, woken at the end."""

import math

import numpy as np
import pytest

from lbdem.dem import Container, Material, Simulation, SphereShape
from lbdem.dem.sleep import Sleeper
from lbdem.errors import ParameterError

D, RHO, G = 1e-3, 2500.0, 9.81


def _sim():
    c = Container.box(lo=(0, 0, 0), hi=(4 * D, 4 * D, 20 * D))
    return Simulation([SphereShape(D / 2)], Material(RHO, restitution=0.3), c, progress=False)


def test_asleep_body_is_not_moved_and_carries_an_awake_one_as_a_fixed_body():
    sim = _sim()
    sim.add(0, [[2 * D, 2 * D, 0.5 * D]])
    sim.run(t_end=0.05, until_rest=False)  # settle on the floor
    sim.set_asleep([True])
    x0 = sim.positions.copy()
    sim.step(1000)  # gravity does not move it, nor does the floor push it
    assert np.array_equal(sim.positions, x0) and np.all(sim.velocities == 0)
    # an awake sphere dropped on it comes to rest on top, its weight carried by the sleeper
    sim.add(0, [[2 * D, 2 * D, 2.0 * D]])
    sim.set_asleep([True, False])
    sim.run(t_end=sim.time + 0.3, until_rest=False)
    assert np.array_equal(sim.positions[0], x0[0])
    top = sim.positions[1]
    assert np.linalg.norm(top - x0[0]) == pytest.approx(D, abs=0.005 * D)  # touching, overlap < 0.5 % d
    assert np.linalg.norm(sim.velocities[1]) < 1e-3
    m = RHO * math.pi * D**3 / 6
    assert np.linalg.norm(sim.forces[1]) < 0.02 * m * G  # contact force balances its weight
    assert np.all(sim.forces[0] == 0)  # no force summed on a sleeper


def test_pair_of_sleepers_is_skipped_and_waking_restores_the_contact():
    sim = _sim()
    sim.add([0, 0], [[2 * D, 2 * D, 0.5 * D], [2 * D, 2 * D, 1.5 * D]])
    sim.run(t_end=0.1, until_rest=False)
    sim.compute_forces()
    f_awake = sim.forces.copy()
    sim.set_asleep([True, True])
    x0 = sim.positions.copy()
    sim.step(500)
    assert np.array_equal(sim.positions, x0)
    sim.set_asleep([False, False])
    sim.compute_forces()
    assert np.allclose(sim.forces, f_awake, atol=1e-3 * RHO * math.pi * D**3 / 6 * G)
    with pytest.raises(ParameterError, match="asleep mask"):
        sim.set_asleep([True])


def test_sleep_rule_depth_and_window():
    """Only slow bodies deeper than `depth` below the lowest moving body fall asleep."""
    sim = _sim()
    z = np.array([0.5, 1.5, 2.5, 3.5, 6.0]) * D
    sim.add(0, np.stack([np.full(5, 2 * D), np.full(5, 2 * D), z], 1))
    sim.velocities = np.array([[0, 0, 0]] * 4 + [[0, 0, -0.05]], float)  # the top one falls
    rb = lambda s: np.full(s.n, D / 2)  # noqa: E731
    sl = Sleeper({"depth": 2.6}, D, G, rb)
    w = sl.window
    assert sl.update(sim, 0.0, 1) == 0  # timers start now
    assert sl.update(sim, 0.5 * w, 1) == 0  # not slow for the window yet
    assert sl.update(sim, 1.01 * w, 1) == 2  # tops 1 d, 2 d < 5.5 d - 2.6 d; 3 d, 4 d are not deeper
    assert sim.asleep.tolist() == [True, True, False, False, False]
    assert sl.wake_all(sim, 2 * w) and not sim.asleep.any()
    assert sl.update(sim, 3 * w, 1) == 0  # nothing sleeps again after the final wake-up
    with pytest.raises(ParameterError, match="sleep.depth"):
        Sleeper({"depth": -1}, D, G, rb)
    with pytest.raises(ParameterError, match="unknown sleep"):
        Sleeper({"deep": 1}, D, G, rb)


def _pour(depth, n=120, seed=3):
    from lbdem.pack import pack
    from lbdem.packing import ParticleSource

    src = ParticleSource([{"kind": "sphere", "radius": D / 2}], np.array([n]), RHO)
    cfg = {"container": {"kind": "box", "size": [4 * D, 4 * D], "periodic_lateral": True},
           "insertion": {"group_size": 10, "rest_speed": 0.3}, "output": {"interval": 0.0},
           "stop": {"t_max": 3.0}, "sleep": {"depth": depth}}
    return pack(src, "vacuum", cfg, seed=seed, progress=False)


def _solid_fraction(p, z0, z1, n=400):
    """Solid fraction of the spheres between heights z0 and z1 (exact slab volumes)."""
    r = D / 2
    z = p.position[:, 2]
    lo = np.clip(z0 - z, -r, r)
    hi = np.clip(z1 - z, -r, r)
    vol = math.pi * (r * r * (hi - lo) - (hi**3 - lo**3) / 3)  # sphere slab volumes
    return float(vol.sum() / ((4 * D) ** 2 * (z1 - z0)))


@pytest.mark.slow
def test_pour_with_sleeping_bulk_ends_awake_at_rest_like_the_full_pour():
    full = _pour(None)
    asleep = _pour(1.0)
    s = asleep.settings
    assert full.settings["sleep"] == {"enabled": False}
    assert s["stop_reason"] == "at rest" and asleep.n_particles == 120
    assert s["sleep"]["asleep_fraction"] > 0.2  # the bulk slept while groups landed (0.30)
    assert s["sleep"]["woken_at_s"] is not None and s["sleep"]["woken_at_s"] < asleep.time
    assert s["final_max_overlap_over_d"] < 0.005
    assert np.all(np.linalg.norm(asleep.velocity, axis=1) < 0.05 * math.sqrt(G * D))
    # same bed: solid fraction of the bed between 1 d above the floor and 1 d below its top
    top = min(full.position[:, 2].max(), asleep.position[:, 2].max()) - 0.5 * D
    a, b = _solid_fraction(full, D, top - D), _solid_fraction(asleep, D, top - D)
    # measured 0.610 / 0.620 (seed 3), 0.615 / 0.611 (seed 4): the seed-to-seed scatter
    assert a == pytest.approx(b, abs=0.02)
    assert 0.5 < a < 0.66  # a random pour of spheres


@pytest.mark.slow
def test_sleeping_state_is_checkpointed_and_resumed(tmp_path):
    import h5py

    from lbdem.pack import pack
    from lbdem.packing import ParticleSource

    src = ParticleSource([{"kind": "sphere", "radius": D / 2}], np.array([120]), RHO)
    cfg = {"container": {"kind": "box", "size": [4 * D, 4 * D], "periodic_lateral": True},
           "insertion": {"group_size": 10, "rest_speed": 0.3}, "output": {"interval": 0.0},
           "stop": {"t_max": 0.5}, "sleep": {"depth": 1.0}, "seed": 3}
    ck = tmp_path / "p.h5.ckpt.h5"
    pack(src, "vacuum", cfg, progress=False, checkpoint=ck, checkpoint_every=1e-9)  # "killed" at t = 0.5 s
    with h5py.File(ck) as f:
        n_asleep = int(f["sleep/asleep"][()].sum())
        steps0 = int(f["sleep"].attrs["asleep_steps"])
        assert 0 < n_asleep < f["position"].shape[0] < 120
    res = pack(src, "vacuum", {**cfg, "stop": {"t_max": 3.0}}, progress=False, checkpoint=ck, resume=True)
    s = res.settings["sleep"]
    assert res.settings["stop_reason"] == "at rest" and res.n_particles == 120
    assert s["asleep_grain_steps"] > steps0 and s["woken_at_s"] is not None


def test_cli_sleep_depth_option():
    import argparse

    from lbdem.commands.pack import add_arguments, config_from_args
    from lbdem.errors import InputError

    ap = argparse.ArgumentParser()
    add_arguments(ap)

    def cfg(*extra):
        return config_from_args(ap.parse_args(["lib.h5", "--out", "p.h5", *extra]))

    assert cfg("--sleep-depth", "1.5")["sleep"] == {"depth": 1.5}
    assert cfg("--sleep-depth", "off")["sleep"] == {"depth": None}
    assert "sleep" not in cfg()
    with pytest.raises(InputError, match="--sleep-depth"):
        cfg("--sleep-depth", "deep")

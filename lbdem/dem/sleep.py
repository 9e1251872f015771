"""Sleeping grains: the resting grains deep in a growing bed are held fixed.

A packing scene pours groups of grains onto a bed that is already at rest; every DEM
step still evaluates all its contacts (a 260-grain sand bed of the seed comparison:
2.4 ms of CPU per step, most of it in the resting bulk; 0.39 ms with the grains 2 d
below the top asleep, ``benchmarks/results/dem.md``).  With ``sleep.depth`` set, a grain
*sleeps* (:meth:`lbdem.dem.Simulation.set_asleep`: not moved, its velocity zero, the
contacts between two sleeping grains and its wall contacts not evaluated) when

1. it has been slow -- ``max(|v|, |omega| r_b) < speed sqrt(g d)`` at every check -- for
   ``window sqrt(d / g)``, and
2. its top (centre + bounding radius ``r_b``) lies more than ``depth`` mean diameters
   ``d`` below the *active front*: the lowest bottom (centre - ``r_b``) of the grains
   that are moving (not slow), or the top of the bed when none is.

A sleeping grain acts on the awake grains as a fixed body (they feel its full contact
force); it does not wake while grains are poured.  When the last group is in and the
scene's rest test passes, every grain is woken and the rest test runs again on the whole
bed: the final state is a full DEM state at rest (the stored packing never holds a
sleeping grain), and the bulk relaxes under the weight added while it slept.

The approximation (stated in the packing's settings): the bed more than ``depth``
diameters below the grains in motion does not rearrange under the impacts and the added
load until the end.  Its effect on the porosity is measured, not assumed
(``benchmarks/results/seed_cases.md``, packing section; ``tests/test_dem_sleep.py``).

``sleep.depth: null`` (the default) turns it off: the trajectory is then bit for bit the
one without this module.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ParameterError

__all__ = ["SLEEP_DEFAULTS", "Sleeper"]

#: defaults of the ``sleep:`` section of the packing settings (mirrored in config/dem_default.yaml)
SLEEP_DEFAULTS = {
    "depth": None,   # mean diameters below the active front; None = off
    "speed": 0.05,   # slow below this, in sqrt(g d)
    "window": 2.0,   # slow for this long, in sqrt(d / g)
}


class Sleeper:
    """The sleep rule of a packing scene (module docstring).

    Parameters
    ----------
    cfg : dict
        The ``sleep`` section (:data:`SLEEP_DEFAULTS` keys).
    d_mean : float
        Mean grain diameter, m.
    g : float
        Gravity, m/s^2.
    bound : callable
        ``bound(sim) -> (N,)`` bounding radii of the bodies, m.

    Attributes
    ----------
    enabled : bool
    final : bool
        Every grain has been woken for the final rest test (no grain sleeps again).
    asleep_steps : int
        Grain-steps spent asleep (statistics).
    woken_at : float or None
        Simulated time of the final wake-up, s.
    """

    def __init__(self, cfg, d_mean, g, bound):
        cfg = {**SLEEP_DEFAULTS, **(cfg or {})}
        unknown = set(cfg) - set(SLEEP_DEFAULTS)
        if unknown:
            raise ParameterError(f"unknown sleep setting(s) {sorted(unknown)}; known: {sorted(SLEEP_DEFAULTS)}")
        depth = cfg["depth"]
        if depth is not None and not (float(depth) > 0):
            raise ParameterError(f"sleep.depth must be > 0 mean diameters (or null: off), got {depth}")
        for k in ("speed", "window"):
            if not (float(cfg[k]) > 0):
                raise ParameterError(f"sleep.{k} must be > 0, got {cfg[k]}")
        self.enabled = depth is not None
        self.depth = None if depth is None else float(depth) * d_mean
        self.v_slow = float(cfg["speed"]) * math.sqrt(g * d_mean)
        self.window = float(cfg["window"]) * math.sqrt(d_mean / g)
        self.bound = bound
        self.slow_since = np.zeros(0)
        self.final = False
        self.asleep_steps = 0
        self.woken_at = None

    # ------------------------------------------------------------------ the rule
    def speeds(self, sim, rb):
        """``max(|v|, |omega| r_b)`` of every body (bounding radii ``rb``), m/s."""
        v = np.linalg.norm(np.asarray(sim.velocities), axis=1)
        w = np.linalg.norm(np.asarray(sim.omegas), axis=1) * rb
        return np.maximum(v, w)

    @staticmethod
    def front(sim, moving, rb):
        """Height of the active front, m: the lowest bottom of the moving bodies, else the bed top."""
        z = np.asarray(sim.positions)[:, 2]
        if moving.any():
            return float(np.min(z[moving] - rb[moving]))
        return float(np.max(z + rb))

    def candidates(self, sim, t):
        """Bodies that fall asleep now (bool (N,)); updates the slow timers."""
        n = sim.n
        if self.slow_since.shape[0] != n:  # bodies were added: the new ones start their timer
            old = self.slow_since
            self.slow_since = np.full(n, np.nan)
            self.slow_since[:old.shape[0]] = old
        asleep = sim.asleep
        rb = self.bound(sim)
        slow = self.speeds(sim, rb) < self.v_slow
        self.slow_since[~slow] = np.nan
        start = slow & np.isnan(self.slow_since)
        self.slow_since[start] = t
        moving = ~slow & ~asleep
        z_top = np.asarray(sim.positions)[:, 2] + rb
        settled = slow & (t - np.nan_to_num(self.slow_since, nan=np.inf) >= self.window - 1e-12)
        return ~asleep & settled & (z_top < self.front(sim, moving, rb) - self.depth)

    def update(self, sim, t, steps):
        """Apply the rule after a chunk of ``steps`` DEM steps ending at time ``t``.

        Returns the number of bodies put to sleep now."""
        if not self.enabled or sim.n == 0:
            return 0
        self.asleep_steps += int(np.count_nonzero(sim.asleep)) * int(steps)
        if self.final:
            return 0
        new = self.candidates(sim, t)
        k = int(np.count_nonzero(new))
        if k:
            sim.set_asleep(sim.asleep | new)
        return k

    def wake_all(self, sim, t):
        """Wake every body for the final rest test; True if any was asleep."""
        if not self.enabled or self.final:
            return False
        self.final = True
        self.woken_at = float(t)
        any_asleep = bool(sim.asleep.any())
        if any_asleep:
            sim.set_asleep(np.zeros(sim.n, bool))
        return any_asleep

    # ------------------------------------------------------------------ records
    def info(self, sim):
        """Statistics for the packing's settings."""
        if not self.enabled:
            return {"enabled": False}
        ps = max(int(sim.stats.get("particle_steps", 0)), 1)
        return {"enabled": True, "depth_m": self.depth, "slow_speed_m_s": self.v_slow, "window_s": self.window,
                "asleep_grain_steps": self.asleep_steps, "asleep_fraction": self.asleep_steps / ps,
                "woken_at_s": self.woken_at}

    def save_state(self, g, sim):
        """Write the timers and the asleep set into an h5py group (checkpoints)."""
        g.create_dataset("asleep", data=np.asarray(sim.asleep, np.int8))
        g.create_dataset("slow_since", data=np.asarray(self.slow_since, float))
        g.attrs["final"] = bool(self.final)
        g.attrs["asleep_steps"] = int(self.asleep_steps)
        g.attrs["woken_at"] = np.nan if self.woken_at is None else float(self.woken_at)

    def load_state(self, g, sim):
        """Restore :meth:`save_state`'s record (after the bodies are back in ``sim``)."""
        self.slow_since = np.asarray(g["slow_since"][()], float)
        self.final = bool(g.attrs["final"])
        self.asleep_steps = int(g.attrs["asleep_steps"])
        w = float(g.attrs["woken_at"])
        self.woken_at = None if math.isnan(w) else w
        sim.set_asleep(np.asarray(g["asleep"][()], bool))

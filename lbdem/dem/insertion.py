"""Putting grains into a container: groups above the bed, a loose rain, or as segmented.

Modes
-----
``groups`` (default, as in the seed study)
    Groups of ``group_size`` (10) grains at random, non-overlapping positions and
    uniformly random orientations in a layer ``drop_height`` above the current bed
    top (highest grain top, or the floor).  The next group comes when the last one
    is *nearly at rest* -- every grain of the last group slower than
    ``rest_speed`` (m/s) once it has had the free-fall time of its drop
    (``min_interval``; a group just released is slow too) -- or at the latest
    ``max_interval`` s after the last insertion.
``rain``
    All grains at once, on a jittered lattice filling a column from ``drop_height``
    above the floor upward: a loose random rain (the 1,000-sphere benchmark); spaced for
    the largest grain that is not an outlier (:func:`rain_radius`), and a layer that
    holds an outlier (a merged segment) spaced for it alone (:func:`rain_sites`), so
    one large grain does not stretch the column.
``as_segmented``
    Library grains at the centroids and orientations they had in the image.  Grains
    that overlap as segmented are separated before release by
    :func:`separate_overlaps` (over-damped relaxation: no gravity, velocities set to
    zero after every step, so they are pushed apart, never launched), then released
    at rest.

Non-overlap of inserted grains is guaranteed geometrically: candidate sites are a
lattice of spacing ``2 r_b (1 + gap) + 2 j`` (``r_b`` the largest bounding radius,
``j`` the jitter amplitude), so two bounding spheres never intersect; sites are
chosen at random and jittered by up to ``j`` in each direction.  Along a periodic
side the spacing is ``2 r_b (1 + gap)`` (as many sites as fit), the row is shifted by
a random fraction of it and each site jittered only by the slack left: a group of ten
grains of bounding radius 0.35-0.39 mm in a 1.74 mm periodic box (the seed study's
sand, 6 mean diameters) gets 2 x 2 sites a layer instead of one, i.e. three layers
instead of ten (issue 10: the ten-layer column, ~9 mm tall, cost ~0.35 s of settling a
group in water and a lattice that tall in the fluid scene).  A group of mixed sizes is
laid out as a rain of its own grains (:func:`rain_sites`), the largest at the bottom,
each layer spaced for the grains in it: the seed comparison's 32 sand groups (bounding
radii 0.11-0.42 mm, median 0.20) stand 4.4 mean d tall on average instead of 8.4 (at
most 8.5 instead of 39: a group holding the largest grain took a layer for each grain).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ParameterError
from ..rotations import random_quaternions

__all__ = ["Inserter", "lattice_sites", "RAIN_OUTLIER_RATIO", "rain_radius", "rain_sites", "separate_overlaps"]


def lattice_sites(container, r_b, z_lo, n_min, *, gap=0.1, jitter=0.25, rng=None, z_max=None):
    """Non-overlapping candidate centres for grains of bounding radius ``r_b``.

    Parameters
    ----------
    container : dict
        ``kind`` box/periodic/cylinder, ``lo``, ``hi``, ``periodic``; cylinders
        ``centre`` and ``radius`` (m).
    r_b : float
        Largest bounding radius, m.
    z_lo : float
        Lowest allowed centre height minus ``r_b`` (bottom of the insertion layer), m.
    n_min : int
        Layers are added upward until at least this many sites exist.
    gap : float
        Extra spacing between bounding spheres, fraction of their diameter.
    jitter : float
        Random displacement amplitude, fraction of ``r_b``.
    rng : numpy.random.Generator
    z_max : float, optional
        Highest allowed centre, m; ParameterError if ``n_min`` sites do not fit.

    Returns
    -------
    (M, 3) array
        Jittered site centres (x, y, z) in random order, ``M >= n_min``.
    """
    rng = rng or np.random.default_rng()
    j = jitter * r_b
    s = 2.0 * r_b * (1.0 + gap) + 2.0 * j
    lo = np.asarray(container["lo"], float)
    hi = np.asarray(container["hi"], float)
    per = np.asarray(container.get("periodic", (False, False, False)), bool)
    axes = []
    jit = np.array([j, j, j])
    for a in range(2):
        L = hi[a] - lo[a]
        if per[a]:
            # a periodic side: sites spaced for the bounding spheres only, the whole row
            # shifted by a random fraction of its spacing (every position is equally
            # likely, as a jitter would make it), each site jittered only by the slack
            # the spacing leaves, so that no two bounding spheres meet across the period
            s_a = 2.0 * r_b * (1.0 + gap)
            n = max(1, int(math.floor(L / s_a)))
            jit[a] = min(j, 0.5 * (L / n - s_a)) if n > 1 else j
            axes.append(lo[a] + (np.arange(n) + 0.5 + rng.random()) * (L / n))
        else:
            inner = L - 2.0 * (r_b + j)
            n = int(math.floor(inner / s)) + 1 if inner >= 0 else 0
            if n < 1:
                raise ParameterError(
                    f"container side {L:g} m is narrower than one grain (bounding diameter {2 * r_b:g} m)")
            axes.append(lo[a] + r_b + j + 0.5 * (inner - (n - 1) * s) + np.arange(n) * s)
    X, Y = np.meshgrid(axes[0], axes[1], indexing="ij")
    X, Y = X.ravel(), Y.ravel()
    if container["kind"] == "cylinder":
        cx, cy = container["centre"]
        R = container["radius"]
        # hexagonal-ish lattice fits a circle better: use the square one and cut
        ok = np.hypot(X - cx, Y - cy) <= R - r_b - j * math.sqrt(2.0)
        X, Y = X[ok], Y[ok]
        if X.size == 0:
            raise ParameterError(f"cylinder radius {R:g} m holds no grain of bounding radius {r_b:g} m")
    per_layer = X.size
    if per[2]:  # fully periodic box: layers evenly over the period, no floor
        Lz = hi[2] - lo[2]
        n_layers = max(1, int(math.floor(Lz / s)))
        zs = lo[2] + (np.arange(n_layers) + 0.5) * (Lz / n_layers)
        if n_layers * per_layer < n_min:
            raise ParameterError(
                f"{n_min} grains do not fit in the periodic box ({n_layers * per_layer} sites of "
                f"spacing {s:g} m): enlarge the box or lower insertion.gap / jitter")
        z_max = None
    else:
        n_layers = max(1, int(math.ceil(n_min / per_layer)))
        z0 = z_lo + r_b + j
        zs = z0 + np.arange(n_layers) * s
    if z_max is not None and zs[-1] > z_max:
        raise ParameterError(
            f"{n_min} grains do not fit between z = {z_lo:g} and {z_max:g} m "
            f"({per_layer} per layer): make the container taller or the groups smaller")
    pts = np.concatenate([np.stack([X, Y, np.full_like(X, z)], 1) for z in zs])
    pts = pts + rng.uniform(-1.0, 1.0, pts.shape) * jit
    if per.any():
        for a in range(3):
            if per[a]:
                pts[:, a] = lo[a] + np.mod(pts[:, a] - lo[a], hi[a] - lo[a])
    # fill the lowest layers first, random sites within them
    order = np.lexsort((rng.random(len(pts)), np.repeat(np.arange(n_layers), per_layer)))
    return pts[order]


#: a grain whose bounding radius exceeds this x the median of a rain is an outlier (a merged
#: or odd segment): it gets a layer spaced for itself instead of spacing the whole rain
RAIN_OUTLIER_RATIO = 1.25


def rain_radius(radii):
    """Bounding radius the rain's lattice is spaced for: the largest one not an outlier, m.

    The largest bounding radius within :data:`RAIN_OUTLIER_RATIO` x the median (the
    user stack of issue 11: 852 of 874 grains within 1.04 x the median, 22 merged or
    odd segments at 1.5-2.5 x; sphere-bed-A: all within 1.013 x).
    """
    radii = np.asarray(radii, float)
    ok = radii <= RAIN_OUTLIER_RATIO * float(np.median(radii))
    return float(radii[ok].max())


def rain_sites(container, radii, z_lo, *, gap=0.1, jitter=0.25, rng=None, r_min=0.0):
    """Sites of a rain of grains of different bounding radii, layer by layer, in order.

    One lattice (:func:`lattice_sites`) per layer, spaced for the largest bounding
    radius of the grains in that layer (at least ``r_min``), not of all grains: one
    odd grain (a merged segment of 2.5 x the others' bounding radius) otherwise
    spaces the whole rain for itself (5 instead of 44 sites a layer in a 10 d
    cylinder: a column 50 bed heights tall).  Grains keep their (random) order; a
    layer takes the next grains while they fit at the largest radius among them.
    Layers stack ``2 r_b (1 + gap) + 2 j`` apart as in one lattice, so no two
    bounding spheres intersect, and no layer holds fewer grains than a layer of the
    single-radius lattice (the column is never taller).

    Parameters
    ----------
    container : dict
        As for :func:`lattice_sites` (not periodic in z).
    radii : (N,) array
        Bounding radius of each grain in insertion order, m.
    z_lo : float
        Bottom of the lowest layer, m.
    gap, jitter : float
        As for :func:`lattice_sites`.
    rng : numpy.random.Generator
    r_min : float
        Smallest radius a layer is spaced for, m (:func:`rain_radius`: grains of nearly
        one size keep one lattice; which columns they fall in sets the axis porosity
        of a narrow bed).

    Returns
    -------
    (N, 3) array
        One site per grain, in the grains' order.
    """
    rng = rng or np.random.default_rng()
    radii = np.asarray(radii, float)
    cap = {}

    def capacity(r):
        if r not in cap:
            cap[r] = len(lattice_sites(container, r, 0.0, 1, gap=gap, jitter=jitter,
                                       rng=np.random.default_rng(0)))
        return cap[r]

    out = np.empty((len(radii), 3))
    i, z = 0, float(z_lo)
    while i < len(radii):
        r, k = max(float(r_min), float(radii[i])), 1
        while i + k < len(radii):
            r2 = max(r, float(radii[i + k]))
            if k + 1 > capacity(r2):
                break
            r, k = r2, k + 1
        out[i:i + k] = lattice_sites(container, r, z, k, gap=gap, jitter=jitter, rng=rng)[:k]
        z += 2.0 * r * (1.0 + gap) + 2.0 * jitter * r
        i += k
    return out


class Inserter:
    """Insertion schedule of a scene (module docstring).

    Parameters
    ----------
    shape_ids : (N,) int array
        Shape id of every grain to insert, in insertion order.
    bounding_radii : (S,) array
        Bounding radius of each shape, m.
    container : dict
        Container description (see :func:`lattice_sites`).
    mode : {"groups", "rain", "as_segmented"}
    group_size : int
        Grains per group (``groups``).
    drop_height : float
        Gap between the bed top and the bottom of the insertion layer, m.
    rest_speed : float
        Next group when every grain of the last group is slower than this, m/s,
        and the group has been in for at least ``min_interval``.
    max_interval : float
        Next group at the latest after this long, s.
    min_interval : float, optional
        Never the next group sooner than this after the last, s.  Default: the
        free-fall time ``sqrt(2 (drop_height + 2 r_b) / g)`` of a grain released
        ``drop_height`` above the bed (``r_b`` the largest bounding radius): a group
        just released is at rest too, and a rest test alone would stack the next
        group on it in mid-air (and run out of container height).  ``0`` turns it off.
    gravity : float
        m/s^2, for the default ``min_interval``.
    gap, jitter : float
        Site spacing margin and jitter (see :func:`lattice_sites`).
    rng : numpy.random.Generator
    segmented_positions, segmented_quaternions : arrays, optional
        Per grain (``as_segmented``).
    """

    def __init__(self, shape_ids, bounding_radii, container, *, mode="groups", group_size=10,
                 drop_height=0.0, rest_speed=0.01, max_interval=1.0, gap=0.1, jitter=0.25,
                 rng=None, segmented_positions=None, segmented_quaternions=None,
                 min_interval=None, gravity=9.81):
        if mode not in ("groups", "rain", "as_segmented"):
            raise ParameterError(f"insertion mode must be groups, rain or as_segmented, got {mode!r}")
        if mode == "groups" and (not isinstance(group_size, (int, np.integer)) or group_size < 1):
            raise ParameterError(f"insertion group_size must be a positive integer, got {group_size!r}")
        if mode == "as_segmented" and segmented_positions is None:
            raise ParameterError("insertion mode as_segmented needs a grain library source (segmented positions)")
        self.shape_ids = np.asarray(shape_ids, np.int64)
        self.brad = np.asarray(bounding_radii, float)
        self.container = container
        self.mode = mode
        self.group_size = int(group_size) if mode == "groups" else len(self.shape_ids)
        self.drop_height = float(drop_height)
        self.rest_speed = float(rest_speed)
        self.max_interval = float(max_interval)
        if min_interval is None:
            r_b = float(self.brad.max()) if self.brad.size else 0.0
            min_interval = math.sqrt(2.0 * (self.drop_height + 2.0 * r_b) / gravity) if gravity > 0 else 0.0
        self.min_interval = min(float(min_interval), self.max_interval)
        self.gap = float(gap)
        self.jitter = float(jitter)
        self.rng = rng or np.random.default_rng()
        self.seg_pos = segmented_positions
        self.seg_q = segmented_quaternions
        self.next_index = 0
        self.last_time = -np.inf
        self.last_group = np.zeros(0, np.int64)
        self.n_groups = 0

    @property
    def done(self):
        return self.next_index >= len(self.shape_ids)

    def due(self, time, speeds):
        """True when the next group should go in.

        Parameters
        ----------
        time : float
            Simulated time, s.
        speeds : (n,) array
            Speeds of the grains in the simulation (insertion order), m/s.
        """
        if self.done:
            return False
        if self.n_groups == 0:
            return True
        if time - self.last_time >= self.max_interval:
            return True
        if time - self.last_time < self.min_interval - 1e-12:
            return False
        g = self.last_group
        return bool(g.size == 0 or np.max(speeds[g]) < self.rest_speed)

    def next_group(self, time, positions, shape_ids_present):
        """Shape ids, positions and orientations of the next group.

        Parameters
        ----------
        time : float
            s.
        positions : (n, 3) array
            Centroids of the grains already in, m.
        shape_ids_present : (n,) int array

        Returns
        -------
        sids : (k,) int, pos : (k, 3), quat : (k, 4)
        """
        i0 = self.next_index
        i1 = min(len(self.shape_ids), i0 + self.group_size)
        sids = self.shape_ids[i0:i1]
        k = i1 - i0
        if self.mode == "as_segmented":
            pos = np.asarray(self.seg_pos, float)[i0:i1]
            quat = np.asarray(self.seg_q, float)[i0:i1]
        else:
            floor = self.container["lo"][2]
            if len(positions):
                top = float(np.max(positions[:, 2] + self.brad[shape_ids_present]))
            else:
                top = floor
            r_b = float(self.brad[sids].max())
            zmax = self.container["hi"][2] - r_b
            z_max = zmax if np.isfinite(zmax) else None
            z_lo = max(top, floor) + self.drop_height
            radii = self.brad[sids]
            per_z = bool(np.asarray(self.container.get("periodic", (False,) * 3), bool)[2])
            r_s = rain_radius(radii) if self.mode == "rain" and k else r_b
            mixed = self.mode == "groups" and k > 1 and float(radii.min()) < r_b * (1.0 - 1e-9)
            if not per_z and mixed:
                # a group of mixed sizes: layers spaced for the grains in them, the largest at the
                # bottom (one large grain otherwise spaces the whole group for itself)
                order = np.argsort(-radii, kind="stable")
                pos = np.empty((k, 3))
                pos[order] = rain_sites(self.container, radii[order], z_lo, gap=self.gap, jitter=self.jitter,
                                        rng=self.rng)
                if z_max is not None and np.any(pos[:, 2] > z_max + self.jitter * r_b + (r_b - radii)):
                    raise ParameterError(f"{k} grains do not fit below z = {z_max:g} m: make the container taller")
            elif not per_z and r_s < r_b:  # a rain with outliers: layers spaced for the grains in them
                pos = rain_sites(self.container, radii, z_lo, gap=self.gap, jitter=self.jitter, rng=self.rng,
                                 r_min=r_s)
                if z_max is not None and pos[:, 2].max() > z_max + self.jitter * r_b:
                    raise ParameterError(f"{k} grains do not fit below z = {z_max:g} m: make the container taller")
            else:
                sites = lattice_sites(self.container, r_b, z_lo, k,
                                      gap=self.gap, jitter=self.jitter, rng=self.rng, z_max=z_max)
                pos = sites[:k]
            quat = random_quaternions(k, self.rng, positive_w=True)
        self.last_group = np.arange(i0, i1)
        self.next_index = i1
        self.last_time = time
        self.n_groups += 1
        return sids, pos, quat


def separate_overlaps(sim, *, tol, max_steps=20000, check_every=50, gravity_off=None):
    """Push overlapping grains apart before release, without giving them speed.

    Over-damped relaxation: the contact forces act for one step, then every
    velocity and angular velocity is set to zero, so a grain moves at most
    ``|F| dt^2 / m`` per step and leaves the relaxation at rest.  Gravity is
    cancelled during it by ``gravity_off(sim)`` (a function that switches it off and
    returns a function restoring it) when given.

    Parameters
    ----------
    sim : lbdem.dem.Simulation
    tol : float
        Stop when ``sim.max_overlap()`` is below this, m.
    max_steps : int
    check_every : int
        Steps between overlap checks.
    gravity_off : callable, optional

    Returns
    -------
    dict
        ``steps`` taken, ``initial_overlap`` and ``final_overlap`` (m).
    """
    restore = gravity_off(sim) if gravity_off else None
    try:
        sim.step(1)  # contacts are only known after a step
        sim.velocities = 0.0
        sim.omegas = 0.0
        ov0 = float(sim.max_overlap())
        steps = 1
        ov = ov0
        while ov > tol and steps < max_steps:
            for _ in range(check_every):
                sim.step(1)
                sim.velocities = 0.0
                sim.omegas = 0.0
            steps += check_every
            ov = float(sim.max_overlap())
    finally:
        if restore:
            restore()
    sim.velocities = 0.0
    sim.omegas = 0.0
    return {"steps": steps, "initial_overlap": ov0, "final_overlap": ov}

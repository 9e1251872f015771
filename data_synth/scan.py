"""Forward model of a lab XMT scan: phase image -> uint16 grey image.

Steps, in this order (all settings recorded by :func:`scan_settings`):

1. grey level per phase: pore 10000, grain 30000, container wall 40000, air outside
   the sample 10000 (air, like the pores of a dry bed);
2. beam-hardening cupping: every level is multiplied by
   ``1 - cupping * (1 - (r / r_edge)^2)`` for ``r < r_edge`` (1 beyond), r the
   distance from the rotation axis (parallel to z).  A uniform phase is thus
   ``cupping`` (10 %) darker on the axis than at the sample edge, parabolic in r.
   ``r_edge`` is the sample's outer radius (container outer radius; for a cube, the
   half-diagonal of its cross-section);
3. partial-volume blur: Gaussian point-spread function of ``sigma`` voxels (the
   blur conserves the mean, so grey levels keep the true volume fractions);
4. optional ring artefacts: ``rings`` concentric rings about the axis (the same in
   every slice, as from a miscalibrated detector column), each a Gaussian ring of
   width 1 voxel, random radius and sign, amplitude 0.1 x (grain - pore) contrast;
5. Gaussian noise of standard deviation ``(grain - pore) / cnr`` (CNR = 5 gives
   4000 grey levels); ``cnr = inf`` gives no noise;
6. rounding and clipping to [0, 65535] (uint16).  At the defaults the pore level
   is 2.5 noise sigma above 0, so clipping changes the mean pore level by < 0.1 %.
"""

from __future__ import annotations

import numpy as np

from lbdem.errors import ParameterError

# phase codes of the phase image
PORE, GRAIN, WALL, AIR = 0, 1, 2, 3
PHASES = {"pore": PORE, "grain": GRAIN, "wall": WALL, "air": AIR}

DEFAULT_LEVELS = {"pore": 10000.0, "grain": 30000.0, "wall": 40000.0, "air": 10000.0}
DEFAULTS = {"sigma": 1.0, "cnr": 5.0, "cupping": 0.10, "rings": 0}
RING_AMPLITUDE = 0.1  # of the grain-pore contrast


def phase_from_labels(labels):
    """Phase image (int8) from a truth label image (0 pore, >0 grain, -1 wall, -2 outside)."""
    labels = np.asarray(labels)
    ph = np.full(labels.shape, PORE, dtype=np.int8)
    ph[labels > 0] = GRAIN
    ph[labels == -1] = WALL
    ph[labels == -2] = AIR
    return ph


def scan_settings(levels=None, sigma=1.0, cnr=5.0, cupping=0.10, rings=0, axis=None,
                  edge_radius=None):
    """The complete, JSON-able set of forward-model settings (for metadata)."""
    lv = dict(DEFAULT_LEVELS)
    if levels:
        unknown = set(levels) - set(lv)
        if unknown:
            raise ParameterError(f"scan levels: unknown phase(s) {sorted(unknown)}; use {sorted(lv)}")
        lv.update({k: float(v) for k, v in levels.items()})
    sigma = float(sigma)
    cnr = float(cnr)
    cupping = float(cupping)
    if not np.isfinite(sigma) or sigma < 0:
        raise ParameterError(f"scan sigma = {sigma}: the point-spread sigma must be >= 0 voxels")
    if not cnr > 0:
        raise ParameterError(f"scan cnr = {cnr}: the contrast-to-noise ratio must be > 0 (inf for no noise)")
    if not (0 <= cupping < 1):
        raise ParameterError(f"scan cupping = {cupping}: give a fraction in [0, 1), e.g. 0.10")
    if int(rings) != rings or rings < 0:
        raise ParameterError(f"scan rings = {rings}: give a whole number of rings >= 0")
    contrast = lv["grain"] - lv["pore"]
    if contrast <= 0:
        raise ParameterError("scan levels: the grain level must be above the pore level")
    return {
        "levels": lv,
        "sigma_voxels": sigma,
        "cnr": cnr,
        "noise_sigma": (contrast / cnr) if np.isfinite(cnr) else 0.0,
        "cupping": cupping,
        "cupping_profile": "1 - cupping * (1 - (r/r_edge)^2) for r < r_edge, r from the rotation axis (z)",
        "rings": int(rings),
        "ring_amplitude": RING_AMPLITUDE * contrast,
        "axis_yx_voxels": None if axis is None else [float(a) for a in axis],
        "edge_radius_voxels": None if edge_radius is None else float(edge_radius),
        "order": "levels -> cupping -> gaussian blur -> rings -> noise -> round/clip uint16",
    }


def forward_model(phase, *, levels=None, sigma=1.0, cnr=5.0, cupping=0.10, rings=0,
                  rng=None, axis=None, edge_radius=None):
    """Simulate a lab XMT scan of a phase image.

    Parameters
    ----------
    phase : (nz, ny, nx) int array
        Phase codes: 0 pore, 1 grain, 2 container wall, 3 air outside the sample
        (see :func:`phase_from_labels`).
    levels : dict, optional
        Grey levels overriding ``DEFAULT_LEVELS`` (keys pore, grain, wall, air).
    sigma : float
        Gaussian point-spread standard deviation, voxels (partial volume).
    cnr : float
        Contrast-to-noise ratio, (grain - pore) / noise sigma; ``inf`` for no noise.
    cupping : float
        Relative darkening on the rotation axis against the sample edge.
    rings : int
        Number of ring artefacts (0 = none).
    rng : numpy.random.Generator or int, optional
        Random source (noise, rings); an int is used as a seed.
    axis : (yc, xc), optional
        Rotation axis position in voxel-index units (default: image centre).
    edge_radius : float, optional
        Sample outer radius in voxels (default: half-diagonal of the cross-section).

    Returns
    -------
    numpy.ndarray of uint16, same shape as ``phase``.

    Examples
    --------
    >>> ph = np.zeros((4, 8, 8), np.int8); ph[:, :, 4:] = GRAIN
    >>> img = forward_model(ph, cnr=np.inf, sigma=0, cupping=0, rng=0)
    >>> int(img[0, 0, 0]), int(img[0, 0, 7])
    (10000, 30000)
    """
    from scipy import ndimage

    phase = np.asarray(phase)
    if phase.ndim != 3:
        raise ParameterError(f"forward_model: phase must be 3-D [z, y, x], got shape {phase.shape}")
    nz, ny, nx = phase.shape
    if axis is None:
        axis = ((ny - 1) / 2.0, (nx - 1) / 2.0)
    if edge_radius is None:
        edge_radius = 0.5 * np.hypot(ny, nx)
    st = scan_settings(levels, sigma, cnr, cupping, rings, axis, edge_radius)
    rng = np.random.default_rng(rng)
    lv = st["levels"]
    table = np.zeros(4, np.float32)
    for name, code in PHASES.items():
        table[code] = lv[name]
    img = table[phase]  # float32 levels
    # cupping: smooth radial factor, the same in every slice
    yy = (np.arange(ny) - axis[0])[:, None]
    xx = (np.arange(nx) - axis[1])[None, :]
    r2 = (yy**2 + xx**2) / float(edge_radius) ** 2
    fac = (1.0 - st["cupping"] * np.clip(1.0 - r2, 0.0, None)).astype(np.float32)
    img *= fac[None, :, :]
    if st["sigma_voxels"] > 0:
        img = ndimage.gaussian_filter(img, st["sigma_voxels"], mode="nearest", truncate=4.0)
    if st["rings"]:
        rr = np.sqrt(r2) * float(edge_radius)
        ring = np.zeros((ny, nx), np.float32)
        radii = rng.uniform(1.0, float(edge_radius), st["rings"])
        signs = rng.choice([-1.0, 1.0], st["rings"])
        for rad, sg in zip(radii, signs):  # a handful of rings, not a voxel loop
            ring += (sg * st["ring_amplitude"] * np.exp(-0.5 * (rr - rad) ** 2)).astype(np.float32)
        img += ring[None, :, :]
    if st["noise_sigma"] > 0:
        for k in range(nz):  # slice by slice: bounded temporary memory
            img[k] += rng.standard_normal((ny, nx), dtype=np.float32) * np.float32(st["noise_sigma"])
    np.rint(img, out=img)
    np.clip(img, 0, 65535, out=img)
    return img.astype(np.uint16)

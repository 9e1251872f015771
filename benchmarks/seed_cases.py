"""The seed study's coupled cases on :mod:`lbdem.coupling` (issue 10).

Usage::

    python benchmarks/seed_cases.py cases                 # (re)write the case files in config/cases/
    python benchmarks/seed_cases.py drag --quick          # coarse variant, ~15 min on one loaded core
    python benchmarks/seed_cases.py drag                  # full table (d = 10, 60 x 60 x 250; hours)
    python benchmarks/seed_cases.py cylinders [--quick]   # L/D = 4 cylinders settling
    python benchmarks/seed_cases.py packing               # vacuum / fluid / plug pour (hours)

Every mode appends its section to ``benchmarks/results/seed_cases.md`` (``--out``) and
writes its PNGs beside it.  ``--threads N`` sets numba's threads (default 1).

Sphere in upward flow (``drag``)
--------------------------------
The seed study's case: a fixed sphere in a box periodic on all faces, the flow driven
upwards by a body force ``f`` on the fluid nodes (``fluid.body_force``).  The case
files are ``config/cases/sphere_upflow_re*.yaml`` (d = 10 voxels, 60 x 60 x 250; the
seed's d = 20 in 120 x 120 x 500 as ``*_paper.yaml``), written by the ``cases`` mode
from :func:`upflow_case`.  Sphere diameter 0.02 m, fluid density 1000 kg/m^3, mean
flow ~0.02 m/s; the viscosity sets Re (mu = rho U d / Re); tau is chosen for a lattice
speed of at most 0.05 (tau <= 2).

Measured per point (after the flow has become steady: the drag coefficient changes by
less than ``--tol`` between two windows):

* drag ``F_D = F_z + f V_p`` (the momentum-exchange force misses the share ``f V_p``
  that a pressure gradient would put on the sphere);
* ``U = (1 - c) u_fluid`` the superficial velocity, ``u_fluid`` the mean over the fluid
  nodes, c = V_p / V_box; ``Re = rho U d / mu``, ``C_d = F_D / (rho U^2 pi d^2 / 8)``;
* ``F_D / F_Stokes`` (3 pi mu d U), ``F_D / F_drag-eq`` (the drag equation with
  Morrison's C_d at the measured Re), C_d against Morrison (2013) and Schiller-Naumann.

Confinement, measured: at Re ~1, 20 and 200 the lateral size W is doubled (at 200
also the length H, the sphere otherwise meeting its own periodic wake).  With
``r = C_d / C_d,Morrison(Re)`` (removes the small Re mismatch between the two runs),
the stated form is ``r(W) = r_inf / (1 - k d / W)`` (the leading term of the periodic
array's drag, Hasimoto 1959: ``K = 1 / (1 - 1.7601 c^(1/3))``, c^(1/3) proportional to
d / L); two widths give ``r_inf`` and ``k`` (the two widest measured at an anchor are
used; a third width, e.g. W = 40 beside 60 and 120, tests the form, and the report also
gives the errors with the same width pair at every anchor).  The confinement factor of a point at
width W is ``C = 1 / (1 - k d / W)`` with k interpolated linearly in ln Re between the three anchors
(constant beyond them); the streamwise factor ``S = r(W, H) / r(W, 2H)`` measured at
Re 20 and 200 at the widest W run with both lengths (the full plan: W = 60, since
120 x 120 x 500 costs 8 x a table point; assumed separable, r(W, H) = r_inf C(W) S(H);
the sphere meets its own periodic wake; the quick variant showed it at
Re 20 with H = 15 d: r(2W) fell below 1) is applied too, interpolated in ln Re from
S = 1 at Re 1 (constant above the last anchor).  Each
point's error is ``C_d / (C_d,corr(Re) C S) - 1`` for Morrison and Schiller-Naumann.

Resolution: at Re 20 and 200 also d = 16 and 20 (same W / d and H / d), with cost.

Cylinders (``cylinders``)
-------------------------
L/D = 4 cylinder (D = 10 voxels; density ratio 2.0; Re ~ 30 on D and the broadside
Hoelzer-Sommerfeld speed, ~21 on the measured one; tau 0.54, a lattice speed of 0.0625 at
the end-on speed (:data:`CYL_CASE`); walls at the sides, periodic top and bottom, box 8 D
wide, 24 D tall; 40 D of settling at the unbounded broadside speed) released horizontal,
2 degrees from vertical and at 45 degrees; the fluid body force balances the excess
weight.  ``--quick``: D = 6, Re 6, box 6 D x 16 D, 0.6 s (~10 D of settling).  The angle of the axis
from horizontal is plotted against time and settled distance (z unwrapped over the
periodic height); each release is its own run (``--release REL``, ``--duration S`` to run
longer; ``--re RE [--ratio R --tau T --tag TAG]`` runs a variant of the case instead, saved as
``seed_cyl_REL_TAG.json``), its trajectory saved to ``seed_cyl_REL.json`` while it runs, ``--report``
tabulates the saved ones.  The settling speed relative to the mean fluid velocity (mean
over the last 5 D settled) is compared with the unbounded terminal speed from Hoelzer &
Sommerfeld (2008), Powder Technol. 184:361, broadside and end-on::

    C_d = 8 / (Re sqrt(phi_perp)) + 16 / (Re sqrt(phi)) + 3 / (sqrt(Re) phi^(3/4))
          + 0.42 10^(0.4 (-log10 phi)^0.2) / phi_perp

(Re and C_d on the volume-equivalent diameter d_v = (3 D^2 L / 2)^(1/3); phi the
sphericity, 0.734 for L/D = 4; phi_perp the crosswise sphericity, pi d_v^2 / 4 over the
projected area, D L broadside; ``lbdem.references.cd_holzer_sommerfeld``), solved with
(rho_p - rho_f) V g = C_d rho_f U^2 pi d_v^2 / 8.  Reported, not asserted (the
correlation's own scatter is ~20 %, and the 8 D box is only 2 L wide).  For the 2-degree
release the growth rate sigma of the tilt from vertical, theta ~ exp(sigma s / D) with s
the settled distance, is fitted while theta is between 1.5 x its start and 30 degrees.

Packing (``packing``)
---------------------
280 whole grains of a library from ``lbdem synth --case sand-300`` (mean equivalent d 0.288
mm, 23 voxels) poured in groups of ten into a laterally periodic box 6 d wide (a bed ~8 d
tall) in vacuum, in the LBM fluid (``lbdem pack --scene fluid``) and in plug flow, three
seeds each (``benchmarks/seed_packing.yaml``; ``--dry-run`` prints the commands, run
them in ``--runs``); the mode reads the packs found there, writes the table (central-region
porosity per pack and per scene with the seed-to-seed scatter, against the seed study's
0.417 / 0.436 / 0.440), the seed study's trend (vacuum densest: asserted where the
difference exceeds twice the scatter, reported otherwise) and the profiles side by side
(``seed_packing_profiles.png``); the lever measurements that made the pour affordable
come from ``seed_packing_levers.json`` beside the results.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from lbdem.references import (  # noqa: E402
    cd_holzer_sommerfeld,
    cd_morrison,
    cd_schiller_naumann,
    cylinder_shape_factors,
    stokes_drag,
)

CASES = ROOT / "config" / "cases"
RESULTS = ROOT / "benchmarks" / "results"
#: sphere diameter (m), fluid density (kg/m^3) and the mean flow speed scale (m/s)
D_SPHERE = 0.02
RHO_F = 1000.0
U_SCALE = 0.02
#: largest lattice flow speed and largest tau of the drag cases
U_LU_MAX = 0.05
TAU_MAX = 2.0
#: the seed study's Re points and the three confinement anchors
RE_POINTS = (0.25, 1.0, 5.0, 20.0, 50.0, 100.0, 200.0, 260.0)
#: the table of the issue's resolution (d = 10)
RE_POINTS_D10 = (0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 260.0)
RE_ANCHORS = (1.0, 20.0, 200.0)


def _name(Re):
    return f"re{Re:g}".replace(".", "p")


# ===================================================================== sphere in upflow
def upflow_numbers(Re, d):
    """Lattice speed, nu (lattice) and tau of a drag point at Re on d voxels."""
    nu_max = (TAU_MAX - 0.5) / 3.0
    u = min(U_LU_MAX, Re * nu_max / d)
    nu = u * d / Re
    return u, nu, 0.5 + 3.0 * nu


def confinement_guess(Re, d, W, H):
    """A rough confinement factor for choosing the body force (only to aim at the
    target Re; the analysis measures the confinement)."""
    c13 = (math.pi / 6.0 * d ** 3 / (W * W * H)) ** (1.0 / 3.0)
    return 1.0 / (1.0 - 1.76 * c13 / (1.0 + 0.15 * Re ** 0.7))


def upflow_case(Re, d=10, W=None, H=None, duration=None, frame="fixed"):
    """Case dict (run-case format, SI) of a fixed sphere in a body-force driven upflow.

    Parameters
    ----------
    Re : float
        Target Reynolds number (the body force is chosen from Schiller-Naumann and a
        rough confinement guess; the measured Re differs by a few per cent).
    d : int
        Sphere diameter in voxels (the sphere is always 0.02 m: the voxel is 0.02 / d).
    W, H : int
        Box width (x, y) and height (z) in voxels; default 6 d and 25 d (the seed's
        120 x 120 x 500 at d = 20).
    frame : {"fixed", "moving"}
        ``fixed``: the seed's fixed sphere in the upflow; from rest, a periodic box
        takes many ``rho U / f`` (10^5 - 10^6 LB steps) to reach the flow, so
        :func:`run_drag_point` starts the fluid at the expected velocity.
        ``moving``: the same flow seen from the fluid (Galilean boost by -U): the sphere
        moves down at U (``motion: prescribed``) through fluid at rest, the same body
        force holding the fluid's mean velocity near zero; it starts at the expected
        relative flow from rest, so ``lbdem run-case`` runs it as it stands.  The case
        files are this form.
    """
    W = 6 * d if W is None else int(W)
    H = 25 * d if H is None else int(H)
    dx = D_SPHERE / d
    mu = RHO_F * U_SCALE * D_SPHERE / Re
    u_lu, nu_lu, tau = upflow_numbers(Re, d)
    nu = mu / RHO_F
    dt = nu_lu * dx * dx / nu
    vbox = W * W * H * dx ** 3
    Fd = 0.5 * RHO_F * U_SCALE ** 2 * cd_schiller_naumann(Re) * math.pi * D_SPHERE ** 2 / 4.0
    f = Fd * confinement_guess(Re, d, W, H) / vbox
    if duration is None:  # ~ 6 flow-throughs or one lateral viscous time, the larger
        steps = max(6.0 * H / u_lu, 1.0 * W * W / nu_lu)
        duration = float(f"{steps * dt:.3g}")
    moving = frame == "moving"
    if frame not in ("fixed", "moving"):
        raise ValueError(f"frame={frame!r}: use fixed or moving")
    return {
        "domain": {"size": [W * dx, W * dx, H * dx], "voxel_size": dx,
                   "boundary": ["periodic", "periodic", "periodic"]},
        "fluid": {"density": RHO_F, "viscosity": float(f"{mu:.6g}"), "tau": float(f"{tau:.6g}"),
                  "body_force": [0.0, 0.0, float(f"{f:.6g}")]},
        "gravity": [0.0, 0.0, 0.0],
        "particles": [{"shape": "sphere", "diameter": D_SPHERE, "density": 2500.0,
                       "position": [0.5 * W * dx, 0.5 * W * dx, 0.25 * H * dx],
                       "motion": "prescribed" if moving else "fixed",
                       "velocity": [0.0, 0.0, -U_SCALE if moving else 0.0]}],
        "time": {"duration": duration, "output_interval": float(f"{duration / 50:.3g}")},
        "method": "mem",
    }


def _init_uniform(sim, u_xyz):
    """Set the fluid to a uniform velocity (lattice units, (x, y, z)) at rest density
    (the engine starts at rest; starting at the expected flow removes the slow global
    acceleration of a periodic box).  Natural AA layout (before the first step), stored
    deviations ``f - w``, Guo velocity ``u`` (so the first moment holds u - F/2)."""
    from lbdem.lbm import lattice

    assert sim.steps == 0
    N = sim.N
    F = sim.body_force_lu
    u = np.asarray(u_xyz, float) - 0.5 * F
    for q in range(19):
        cz, cy, cx = lattice.C[q]
        cu = cx * u[0] + cy * u[1] + cz * u[2]
        v = lattice.W[q] * (3.0 * cu + 4.5 * cu * cu - 1.5 * float(u @ u))
        sim.f[q * N:(q + 1) * N] = v
    sim._boundary()


def run_drag_point(Re, d, W=None, H=None, *, tol=1e-3, max_steps=None, threads=1, label="",
                   frame="fixed", window=None, checkpoint=None, checkpoint_every=600.0):
    """Run one upflow point to steady state and return its measurements (dict).

    ``window``: LB steps per force average (default: half a flow-through or a tenth of the
    lateral viscous time W^2 / nu, the shorter, at least 200).

    ``checkpoint``: path of a restart file. When it exists the point continues from it (the
    fluid, the window history and the time spent so far; written for the same case, else a
    ParameterError); while running it is rewritten (atomically) at the end of the first window
    after every ``checkpoint_every`` wall seconds, removed when the point converges or a guard
    stops it, and kept when it ends at ``max_steps`` (a rerun with a larger cap goes on). A point
    that needs more steps than one sitting allows (the wide confinement anchors: 10^5 steps of
    3.6 M nodes) is run in pieces this way; a killed run loses at most ``checkpoint_every``.

    The force is averaged over each window (a whole number of voxel crossings in the
    moving frame); U = (1 - c)(u_fluid - v_p) at the window's end; steady when C_d
    changes by less than ``tol`` between three successive windows."""
    from lbdem.coupling.case import case_from_dict
    from lbdem.coupling.engine import CoupledSimulation

    cd_ = upflow_case(Re, d, W, H, frame=frame)
    case = case_from_dict(cd_, source=f"upflow Re={Re:g} d={d}")
    W = W or 6 * d
    H = H or 25 * d
    sim = CoupledSimulation(case, progress=False, threads=threads)
    u_lu, nu_lu, tau = upflow_numbers(Re, d)
    moving = frame == "moving"
    if not moving:
        _init_uniform(sim, (0.0, 0.0, u_lu))
    dx, dt = sim.dx, sim.dt
    vz = -U_SCALE if moving else 0.0
    mu = case.fluid.viscosity
    f = case.fluid.body_force[2]
    vp = math.pi / 6.0 * D_SPHERE ** 3
    vbox = W * W * H * dx ** 3
    c = vp / vbox
    if window is None:
        window = int(max(200, min(0.5 * H / u_lu, 0.1 * W * W / nu_lu)))
    window = int(window)
    if moving:  # whole voxel crossings
        cross = max(1, int(round(1.0 / u_lu)))
        window = max(cross, window // cross * cross)
    default = int(max(6.0 * H / u_lu, 1.0 * W * W / nu_lu))
    max_steps = default if max_steps is None else min(int(max_steps), default)
    # never steady before two flow-throughs and a third of the lateral viscous time
    min_steps = min(max_steps, int(max(2.0 * H / u_lu, 0.3 * W * W / nu_lu)))
    from lbdem.errors import StabilityError

    hist = []
    t0 = time.perf_counter()
    c0 = time.process_time()
    if checkpoint is not None and Path(checkpoint).exists():
        from lbdem.coupling.output import load_checkpoint

        st = load_checkpoint(checkpoint, case=case)
        if int(st["window"]) != window:
            from lbdem.errors import ParameterError

            raise ParameterError(f"{checkpoint}: written with a force window of {st['window']} steps, this run "
                                 f"has {window}; pass the same window or remove the file")
        sim.load_state_dict(st["sim"])
        hist = [tuple(h) for h in np.asarray(st["hist"]).reshape(-1, 5).tolist()]
        t0 -= float(st["wall_s"])
        c0 -= float(st["cpu_s"])
        print(f"   {label} resumed from {checkpoint} at step {sim.steps}", file=sys.stderr, flush=True)
    t_ck = time.perf_counter()
    converged = False
    stopped = ""
    n_fluid = W * W * H - int(np.count_nonzero(sim.owner >= 0))
    while sim.steps < max_steps:
        # the window mean of the force: the start launches sound waves that ring in a
        # periodic box at low viscosity (+-4 % at Re 20 between single samples)
        Fz = 0.0
        try:
            for _ in range(window):
                sim.step(1)
                Fz += float(sim.F_si[0, 2])
            u = float(sim.fluid_sums()["u_mean"][2]) * dx / dt
        except StabilityError as exc:  # a guard stopped the point: recorded, not forced
            stopped = f"step {sim.steps}: {exc}"
            print(f"   STOPPED {stopped}", file=sys.stderr, flush=True)
            break
        Fz /= window
        U = (1.0 - c) * (u - vz)
        FD = Fz + f * vp
        cd = FD / (0.125 * RHO_F * U * U * math.pi * D_SPHERE ** 2)
        # r = C_d / C_d,Morrison(Re now): the convergence measure (the flow's Re itself may still
        # drift slowly towards the body force's balance; C_d then follows Re, r does not)
        hist.append((sim.steps, U, FD, cd, cd / cd_morrison(RHO_F * U * D_SPHERE / mu)))
        el = time.perf_counter() - t0
        print(f"   {label} Re {Re:g} d {d} {W}x{W}x{H}: step {sim.steps}/{max_steps} C_d {cd:.5g} "
              f"Re {RHO_F * U * D_SPHERE / mu:.4g} mach_max {sim.mach_max:.3f} {el:.0f} s "
              f"({n_fluid * sim.steps / el / 1e6:.1f} MLUPS, cpu {time.process_time() - c0:.0f} s)", file=sys.stderr, flush=True)
        if len(hist) >= 4 and sim.steps >= min_steps:
            tail, ok = _aitken([h[4] for h in hist[-3:]])
            if ok and abs(tail) < tol * abs(hist[-1][4]):
                converged = True
                break
        if checkpoint is not None and time.perf_counter() - t_ck >= checkpoint_every:
            _save_drag_checkpoint(checkpoint, sim, case, hist, window, time.perf_counter() - t0,
                                  time.process_time() - c0)
            t_ck = time.perf_counter()
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    if checkpoint is not None:
        if converged or stopped:
            Path(checkpoint).unlink(missing_ok=True)
        else:  # ended at max_steps: a rerun with a larger cap continues from here
            _save_drag_checkpoint(checkpoint, sim, case, hist, window, wall, cpu)
    if not hist:
        return {"label": label, "Re_target": Re, "d": d, "W": W, "H": H, "tau": tau, "steps": sim.steps,
                "wall_s": wall, "cpu_s": cpu, "stopped": stopped, "mach_max": sim.mach_max, "frame": frame,
                "converged": False, "history": hist}
    steps, U, FD, cd, r = hist[-1]
    # the remaining approach (geometric, Aitken, on r) is added: the drag creeps towards its
    # steady value over the lateral viscous time W^2 / nu
    tail, ok = _aitken([h[4] for h in hist[-3:]]) if len(hist) >= 3 else (0.0, False)
    drift = abs(tail) / abs(r) if ok else (abs(hist[-1][4] - hist[-2][4]) / abs(r) if len(hist) > 1
                                           else float("nan"))
    if ok:
        FD *= 1.0 + tail / r
        cd *= 1.0 + tail / r
    Rem = RHO_F * U * D_SPHERE / mu
    return {"stopped": stopped, "mach_max": sim.mach_max, "window": window, "label": label, "Re_target": Re, "d": d, "W": W, "H": H, "tau": tau, "Re": Rem, "U": U,
            "F": FD, "cd": cd, "F_stokes": FD / stokes_drag(mu, D_SPHERE, U),
            "F_drag_eq": cd / cd_morrison(Rem), "r_M": cd / cd_morrison(Rem),
            "r_SN": cd / cd_schiller_naumann(Rem), "steps": steps, "wall_s": wall, "cpu_s": cpu,
            "mlups_cpu": n_fluid * steps / max(cpu, 1e-9) / 1e6,
            "mlups": n_fluid * steps / wall / 1e6, "converged": converged, "drift": drift,
            "balance": (FD - f * vbox) / (f * vbox), "c": c, "frame": frame, "history": hist,
            "windows": [[h[0], RHO_F * h[1] * D_SPHERE / mu, h[3], h[4]] for h in hist]}


def _save_drag_checkpoint(path, sim, case, hist, window, wall, cpu):
    """The restart file of a drag point (see :func:`run_drag_point`)."""
    from lbdem.coupling.output import save_checkpoint

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    save_checkpoint({"sim": sim.state_dict(), "hist": np.asarray(hist, dtype=float).reshape(-1, 5),
                     "window": int(window), "wall_s": float(wall), "cpu_s": float(cpu)}, path, case=case)


def _aitken(v):
    """Remaining change of a geometrically converging sequence (last three values):
    (tail, ok); ok is False when the ratio of successive changes is not in (0, 0.95)."""
    d1, d2 = v[-2] - v[-3], v[-1] - v[-2]
    if d1 == 0.0:
        return 0.0, d2 == 0.0
    q = d2 / d1
    if not 0.0 < q < 0.95:
        return 0.0, False
    return d2 * q / (1.0 - q), True


def confinement_fit(p_w, p_2w):
    """``r(W) = r_inf / (1 - k d / W)`` through two widths: (r_inf, k).

    Hasimoto's (1959) form for a periodic array, ``K = 1 / (1 - 1.7601 c^(1/3) + ...)``
    with ``c^(1/3)`` proportional to d / L, kept to its leading term (a cubic cell gives
    k = 1.7601 (pi / 6)^(1/3) = 1.42 in creeping flow)."""
    x1 = p_w["d"] / p_w["W"]
    x2 = p_2w["d"] / p_2w["W"]
    r1, r2 = p_w["r_M"], p_2w["r_M"]
    # r1 (1 - k x1) = r2 (1 - k x2)
    k = (r1 - r2) / (r1 * x1 - r2 * x2)
    return r1 * (1.0 - k * x1), k


def _interp_lnre(Re, anchors):
    """Linear interpolation in ln Re through [(Re_i, v_i)], constant outside."""
    xs = np.log([a for a, _ in anchors])
    vs = np.array([v for _, v in anchors])
    o = np.argsort(xs)
    return float(np.interp(math.log(Re), xs[o], vs[o]))


def correction(Re, d, W, ks, S200):
    """Confinement factor C S of a point (see the module docstring)."""
    k = _interp_lnre(Re, ks) if ks else 0.0
    C = 1.0 / (1.0 - k * d / W)
    S = 1.0
    if S200:
        S = _interp_lnre(Re, [(1.0, 1.0)] + [(r, v) for r, v, *_ in S200]) if Re > 1.0 else 1.0
    return C * S


def drag_plan(quick):
    """(production points, confinement pairs, streamwise triple, resolution points)."""
    if quick:
        d, W, H = 6, 36, 90
        prod = [(Re, d, W, H) for Re in (1.0, 5.0, 20.0)]
        pairs = {1.0: [(1.0, 6, 24, 90), (1.0, 6, 48, 90)],
                 20.0: [(20.0, 6, 24, 90), (20.0, 6, 48, 90)]}
        return prod, pairs, [(20.0, 6, 48, 90), (20.0, 6, 48, 180)], []
    prod = [(Re, 10, 60, 250) for Re in RE_POINTS_D10]
    pairs = {Re: [(Re, 10, 60, 250), (Re, 10, 120, 250)] for Re in RE_ANCHORS}
    # streamwise at W = 60 (the 120 x 120 x 500 box is 8 x the cost of the table's point):
    # assumes the correction separates, r(W, H) = r_inf C(W) S(H)
    stream = [(20.0, 10, 60, 250), (20.0, 10, 60, 500), (200.0, 10, 60, 250), (200.0, 10, 60, 500)]
    res = [(Re, dd, 6 * dd, 25 * dd) for Re in (20.0, 200.0) for dd in (16, 20)]
    return prod, pairs, stream, res


def _key(Re, d, W, H, frame):
    return ",".join(map(str, (float(Re), int(d), int(W), int(H), frame)))


def save_point(store, key, point):
    """Merge one finished point into the JSON store (locked: several runs may finish at
    once; the file is re-read under the lock, written to a temporary name and renamed)."""
    import fcntl
    import json

    with open(f"/tmp/{store.name}.lock", "w") as lk:
        fcntl.flock(lk, fcntl.LOCK_EX)
        saved = json.loads(store.read_text()) if store.exists() else {}
        saved[key] = point
        tmp = store.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(json.dumps(saved, indent=1))
        os.replace(tmp, store)


def _pop_queue(path):
    """First line of a queue file (removed under a lock), None when it is empty."""
    import fcntl

    with open(f"/tmp/{path.name}.lock", "w") as lk:
        fcntl.flock(lk, fcntl.LOCK_EX)
        lines = [ln for ln in path.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
        if not lines:
            return None
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text("".join(ln + "\n" for ln in lines[1:]))
        os.replace(tmp, path)
        return lines[0]


def drag(args):
    import json

    prod, pairs, stream, res = drag_plan(args.quick)
    store = Path(args.out).with_name("seed_drag_quick.json" if args.quick else "seed_drag.json")
    # measured points are kept (JSON beside the results) so that an interrupted table resumes
    saved = json.loads(store.read_text()) if store.exists() and not args.fresh else {}
    cache = {}
    for k, v in saved.items():
        Re, d, W, H, frame = k.split(",")
        if frame == args.frame:
            cache[(float(Re), int(d), int(W), int(H))] = v

    def ckpt(key):
        return (Path(args.checkpoint_dir) / f"drag_{_key(*key, args.frame).replace(',', '_')}.ckpt.h5"
                if args.checkpoint_dir else None)

    def get(key, label, window=None, max_steps=None):
        if not args.report and ckpt(key) is not None and ckpt(key).exists():
            cache.pop(key, None)  # a point left unfinished goes on from its restart file
        if key not in cache:
            if args.report:
                return None
            Re, d, W, H = key
            print(f"drag: Re {Re:g} d {d} box {W}x{W}x{H} ...", file=sys.stderr, flush=True)
            ck = ckpt(key)
            p = run_drag_point(Re, d, W, H, tol=args.tol, threads=args.threads, label=label,
                               max_steps=max_steps or args.max_steps, frame=args.frame, window=window,
                               checkpoint=ck, checkpoint_every=args.checkpoint_every)
            p.pop("history", None)
            p["load_start_end"] = [None, os.getloadavg()[0]]
            p["finished_utc"] = f"{_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M}"
            cache[key] = p
            save_point(store, _key(Re, d, W, H, args.frame), p)
            if "cd" in p:
                print(f"   Re {p['Re']:.3g} Cd {p['cd']:.4g} r_M {p['r_M']:.4f} steps {p['steps']} "
                      f"{p['wall_s']:.0f} s conv {p['converged']} {p['stopped']}", file=sys.stderr, flush=True)
        p = cache[key]
        return p if p is not None and "cd" in p else (None if args.report else p)

    if args.run:  # the given points only (each saved as it finishes), no report
        for spec in args.run:
            Re, d, W, H = (float(x) for x in spec.split(","))
            get((Re, int(d), int(W), int(H)), args.label)
        return
    if args.queue:  # take points from a shared queue file until it is empty (several runners)
        while True:
            item = _pop_queue(Path(args.queue))
            if item is None:
                return
            spec, *opts = item.split()
            Re, d, W, H = (float(x) for x in spec.split(","))
            kw = dict(o.split("=") for o in opts)
            key = (Re, int(d), int(W), int(H))
            cache.pop(key, None) if kw.pop("rerun", None) else None
            get(key, kw.pop("label", args.label), window=kw.get("window"),
                max_steps=int(kw["max_steps"]) if "max_steps" in kw else None)
    for a, b in pairs.values():  # the planned widths (run unless --report)
        get(a, "conf"), get(b, "conf")
    for a, b in zip(stream[0::2], stream[1::2]):
        get(a, "stream"), get(b, "stream")
    ok = {k: v for k, v in cache.items() if v is not None and "cd" in v}
    # an anchor moves every point's correction: only converged widths and lengths are used
    # (a 0.3 % drift in r at W = 2 W0 moves k by ~10 %); the others are listed, not fitted
    unsteady = {k: v for k, v in ok.items() if not anchor_converged(v)
                and any(k in a for a in list(pairs.values()) + [stream])}
    ok = {k: v for k, v in ok.items() if k not in unsteady}
    d0, H0 = prod[0][1], prod[0][3]
    ks, fits = [], []
    for Ra in sorted({a[0][0] for a in pairs.values()}):
        pts = sorted((v for k, v in ok.items() if k[0] == Ra and k[1] == d0 and k[3] == H0), key=lambda v: v["W"])
        if len(pts) < 2:
            continue
        # the two widest give the correction; every other pair is shown beside them
        last = (len(pts) - 2, len(pts) - 1)
        others = [(a, b) for a in range(len(pts)) for b in range(a + 1, len(pts)) if (a, b) != last]
        for i, j in [last] + others:
            r_inf, k = confinement_fit(pts[i], pts[j])
            fits.append((pts[i], pts[j], r_inf, k, (i, j) == last))
            if (i, j) == last:
                ks.append((pts[j]["Re"], k))
    # the same pair of widths at every anchor (the two widest common ones), when it differs
    # from the widest pairs: a second correction, so that the table shows what the choice does
    widths = [{v["W"] for k, v in ok.items() if k[0] == Ra and k[1] == d0 and k[3] == H0}
              for Ra in sorted({a[0][0] for a in pairs.values()})]
    widths = [w for w in widths if len(w) >= 2]
    common = sorted(set.intersection(*widths)) if widths else []
    ks2, pair2 = [], None
    if len(common) >= 2 and any(not (f[0]["W"] == common[-2] and f[1]["W"] == common[-1]) for f in fits if f[4]):
        pair2 = (common[-2], common[-1])
        ks2 = [(f[1]["Re"], f[3]) for f in fits if (f[0]["W"], f[1]["W"]) == pair2]
    S200 = []
    for Ra in sorted({a[0] for a in stream[0::2]}):
        cand = [(k[2], v, ok.get((Ra, d0, k[2], 2 * H0))) for k, v in ok.items()
                if k[0] == Ra and k[1] == d0 and k[3] == H0]
        cand = [c for c in cand if c[2] is not None]
        if cand:
            _, pa, pb = max(cand, key=lambda c: c[0])
            S200.append((pa["Re"], pa["r_M"] / pb["r_M"], pa, pb))
    stopped = [cache[key] for key in prod + res if key in cache and "cd" not in cache[key]]
    missing = [key for key in prod + res if key not in cache]
    rows = [p for p in (get(key, "prod") for key in prod) if p is not None and "cd" in p]
    rrows = [p for p in (get(key, "res") for key in res) if p is not None and "cd" in p]
    rrows += [p for p in rows if p["Re_target"] in (20.0, 200.0)]
    text = drag_markdown(rows, fits, S200, ks, rrows, args, stopped=stopped, missing=missing, ks2=ks2,
                         pair2=pair2, unsteady=list(unsteady.values()))
    png = plot_drag(rows, ks, S200, Path(args.out).parent, args.quick)
    text += f"\n![C_d against Re]({png.name})\n"
    write_section(Path(args.out), "drag-quick" if args.quick else "drag", text)


#: largest remaining change (relative, extrapolated) of a confinement anchor that is fitted
ANCHOR_DRIFT = 2e-3


def anchor_converged(p):
    """Whether a measured point may serve as a confinement anchor: converged by the run's
    own rule, or its remaining (extrapolated) change at most ``ANCHOR_DRIFT``."""
    drift = p.get("drift", float("nan"))
    return bool(p.get("converged")) or (math.isfinite(drift) and drift <= ANCHOR_DRIFT)


def _target(p, err, ks=True):
    """The issue's target of a point: 5 % for Re <= 20 at d >= 10, 10 % above at d >= 16;
    not judged without a measured confinement or with more than 1 % left to converge."""
    if not ks:
        return "not judged (no confinement measured)"
    if p.get("drift", 0.0) > 0.01:
        return f"not judged (not converged: {100 * p['drift']:.1f} % left)"
    if p["Re_target"] <= 20.0:
        lim, dmin = 0.05, 10
    else:
        lim, dmin = 0.10, 16
    if p["d"] < dmin:
        return f"n/a (d < {dmin})"
    return f"{'PASS' if abs(err) <= lim else 'FAIL'} ({100 * lim:.0f} %)"


def _alt(p, ks2, S200):
    cs = correction(p["Re"], p["d"], p["W"], ks2, S200)
    return (f"{100 * (p['cd'] / (cd_morrison(p['Re']) * cs) - 1):+.1f} %, "
            f"{100 * (p['cd'] / (cd_schiller_naumann(p['Re']) * cs) - 1):+.1f} % | ")


def _cost(p):
    cpu = p.get("cpu_s")
    return (f"{p['steps']} | {p['wall_s']:.0f} | {cpu:.0f} | {p.get('mlups_cpu', float('nan')):.1f}"
            if cpu is not None else f"{p['steps']} | {p['wall_s']:.0f} | - | ({p['mlups']:.1f} wall)")


def drag_markdown(rows, fits, S200, ks, rrows, args, stopped=(), missing=(), ks2=(), pair2=None,
                  unsteady=()):
    q = " (QUICK VARIANT: coarse, few points -- not the issue's table)" if args.quick else ""
    out = [f"## Sphere in upward flow: drag over Re{q}", "",
           f"Command: `python3 benchmarks/seed_cases.py drag{' --quick' if args.quick else ''} "
           f"--threads {args.threads}{' --max-steps %d' % args.max_steps if args.max_steps else ''}"
           f"{' --frame moving' if args.frame == 'moving' else ''}{' --report' if args.report else ''}`"
           f" (the points ran as `drag --run RE,D,W,H --max-steps 8000`, saved in "
           f"`{'seed_drag_quick' if args.quick else 'seed_drag'}.json`); report written {_env()}.", "",
           "Fixed sphere, box periodic on all faces, flow driven by a body force f on the fluid nodes, the fluid "
           "started at the expected velocity; F_D = F_z + f V_p, U = (1 - c) u_fluid (superficial), "
           "Re = rho U d / mu, C_d = F_D / (rho U^2 pi d^2 / 8). r = C_d / C_d,Morrison(Re). "
           "Morrison (2013): `C_d = 24/Re + 2.6 (Re/5) / (1 + (Re/5)^1.52) + 0.411 (Re/2.63e5)^-7.94 / "
           "(1 + (Re/2.63e5)^-8) + 0.25 (Re/1e6) / (1 + Re/1e6)` (F. A. Morrison, Data Correlation for Drag "
           "Coefficient for Sphere, Michigan Tech, 2013; `lbdem.references.cd_morrison`); Schiller-Naumann "
           "`24/Re (1 + 0.15 Re^0.687)`.", "",
           "### Confinement (measured)", "",
           "Lateral: r(W) = r_inf / (1 - k d/W) (Hasimoto's periodic-array form, leading term) through two "
           "widths at the same H; C(W) = 1 / (1 - k d/W). The two widest measured widths give k (row marked "
           "used); where a third width ran, the other pairs show how well the form holds.", "",
           "| Re | d | W1 -> W2 | H | r(W1) | r(W2) | r_inf (unbounded, vs Morrison) | k | C at W1 | cost of the W2 "
           "point: steps / wall s / cpu s |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for pa, pb, r_inf, k, used in fits:
        out.append(f"| {pa['Re']:.3g} | {pa['d']} | {pa['W']} -> {pb['W']}{' (used)' if used else ''} | {pa['H']} | "
                   f"{pa['r_M']:.4f} | "
                   f"{pb['r_M']:.4f} | {r_inf:.4f} ({100 * (r_inf - 1):+.1f} %) | {k:.3f} | "
                   f"{1 / (1 - k * pa['d'] / pa['W']):.4f} | {pb['steps']} / {pb['wall_s']:.0f} / "
                   f"{pb.get('cpu_s', float('nan')):.0f} |")
    if unsteady:
        out += ["", f"Not used as anchors (not converged: remaining change > {100 * ANCHOR_DRIFT:.1f} %): "
                + ", ".join(f"Re {p['Re_target']:g} W {p['W']} H {p['H']} ({100 * p['drift']:.2f} % left, "
                            f"{p['steps']} steps)" for p in unsteady) + "."]
    if S200:
        out += ["", "Streamwise: S = r(W, H) / r(W, 2H) (the sphere meets its own periodic wake); "
                + ", ".join(f"{v:.4f} at Re {r:.3g} (W = {pa['W']}, H {pa['H']} -> {pb['H']}, "
                            f"2H point {pb['steps']} steps, {pb['wall_s']:.0f} s, "
                            f"{'steady' if pb['drift'] < 0.005 else 'NOT steady'}: "
                            f"{100 * pb['drift']:.2f} % change over its last window)" for r, v, pa, pb in S200)
                + "; interpolated in ln Re from S = 1 at Re 1 (constant above the last); assumed separable "
                  "from the lateral factor (r(W, H) = r_inf C(W) S(H)) and 2H long enough."]
    else:
        out += ["", "Streamwise length: not measured yet (S = 1)."]
    out += ["", "k between the anchors: linear in ln Re, constant outside: "
            + (", ".join(f"k({r:.3g}) = {k:.3f}" for r, k in ks) if ks else "none measured yet (C = 1)")
            + ". Each point's error: C_d / (C_d,corr(Re) C S) - 1."
            + (f" Beside it, the error with k from the same widths {pair2[0]} -> {pair2[1]} at every anchor: "
               + ", ".join(f"k({r:.3g}) = {k:.3f}" for r, k in ks2) + "." if pair2 else ""), "",
            "### Points", "",
            "| Re | d | box | tau | F/F_Stokes | F/F_drag-eq (Morrison) | C_d | C_d Morrison | C_d S-N | "
            "confinement C S | err vs corrected Morrison | err vs corrected S-N | issue target (Morrison) | "
            + (f"err vs Morrison, S-N (k from W {pair2[0]} -> {pair2[1]}) | " if pair2 else "")
            + "steps | wall (s) | cpu (s) | MLUPS (cpu) | max Mach | converged (remaining, extrapolated) |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|" + ("---|" if pair2 else "")]
    for p in rows:
        cs = correction(p["Re"], p["d"], p["W"], ks, S200)
        eM = p["cd"] / (cd_morrison(p["Re"]) * cs) - 1.0
        eS = p["cd"] / (cd_schiller_naumann(p["Re"]) * cs) - 1.0
        mach = p.get("mach_max")
        out.append(f"| {p['Re']:.3g} | {p['d']} | {p['W']}x{p['W']}x{p['H']} | {p['tau']:.4g} | "
                   f"{p['F_stokes']:.3f} | {p['F_drag_eq']:.3f} | {p['cd']:.4g} | {cd_morrison(p['Re']):.4g} | "
                   f"{cd_schiller_naumann(p['Re']):.4g} | {cs:.4f} | {100 * eM:+.1f} % | {100 * eS:+.1f} % | "
                   f"{_target(p, eM, ks)} | {_alt(p, ks2, S200) if pair2 else ''}{_cost(p)} | {'-' if mach is None else f'{mach:.3f}'} | "
                   f"{'yes' if p['converged'] else 'NO'} ({100 * p['drift']:.2f} %) |")
    for p in stopped:
        out.append(f"| ({p['Re_target']:g}) | {p['d']} | {p['W']}x{p['W']}x{p['H']} | {p['tau']:.4g} | "
                   f"STOPPED by a guard: {p['stopped']} | | | | | | | | | {p['steps']} | {p['wall_s']:.0f} | "
                   f"{p.get('cpu_s', float('nan')):.0f} | | {p.get('mach_max', float('nan')):.3f} | |")
    if missing:
        out += ["", "Not run (time): " + ", ".join(f"Re {k[0]:g} d {k[1]} {k[2]}x{k[2]}x{k[3]}" for k in missing)
                + "."]
    if rrows and len({p["d"] for p in rrows}) > 1:
        out += ["", "### Resolution (W = 6 d, H = 25 d)", "",
                "| Re | d | C_d | r vs Morrison (raw) | err vs corrected Morrison | issue target | steps | wall (s) | "
                "cpu (s) | MLUPS (cpu) |",
                "|---|---|---|---|---|---|---|---|---|---|"]
        for p in sorted(rrows, key=lambda p: (p["Re_target"], p["d"])):
            cs = correction(p["Re"], p["d"], p["W"], ks, S200)
            eM = p["cd"] / (cd_morrison(p["Re"]) * cs) - 1.0
            out.append(f"| {p['Re']:.3g} | {p['d']} | {p['cd']:.4g} | {p['r_M']:.4f} | {100 * eM:+.1f} % | "
                       f"{_target(p, eM, ks)} | {_cost(p)} |")
    out.append("")
    return "\n".join(out)


def plot_drag(rows, ks, S200, folder, quick):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    Re = np.logspace(-1, math.log10(300), 200)
    fig, ax = plt.subplots(1, 3, figsize=(14, 4), constrained_layout=True)
    ax[0].loglog(Re, cd_morrison(Re), "k-", label="Morrison (2013)")
    ax[0].loglog(Re, cd_schiller_naumann(Re), "k--", label="Schiller-Naumann")
    if rows:
        p0 = rows[0]
        corr = [cd_morrison(r) * correction(r, p0["d"], p0["W"], ks, S200) for r in Re]
        ax[0].loglog(Re, corr, "C1:", label=f"Morrison x measured confinement (W = {p0['W']})")
    conv = [p for p in rows if p.get("drift", 0.0) <= 0.01]
    unc = [p for p in rows if p.get("drift", 0.0) > 0.01]
    ax[0].loglog([p["Re"] for p in conv], [p["cd"] for p in conv], "o", label="LBM (momentum exchange)")
    if unc:
        ax[0].loglog([p["Re"] for p in unc], [p["cd"] for p in unc], "x", color="C0",
                     label="LBM, not converged (> 1 % left)")
    ax[0].set_xlabel("Re")
    ax[0].set_ylabel("C_d")
    ax[0].legend(fontsize=8)
    ax[1].semilogx([p["Re"] for p in rows], [p["F_stokes"] for p in rows], "o-", label="F / F_Stokes")
    ax[1].semilogx([p["Re"] for p in rows], [p["F_drag_eq"] for p in rows], "s-",
                   label="F / F_drag-eq (Morrison)")
    ax[1].axhline(1.0, color="k", lw=0.5)
    ax[1].set_xlabel("Re")
    ax[1].legend(fontsize=8)
    rs = [p["Re"] for p in rows]
    cs = [correction(p["Re"], p["d"], p["W"], ks, S200) for p in rows]
    ax[2].semilogx(rs, [100 * (p["cd"] / (cd_morrison(p["Re"]) * c) - 1) for p, c in zip(rows, cs)], "o",
                   label="vs corrected Morrison")
    ax[2].semilogx([p["Re"] for p in unc], [100 * (p["cd"] / (cd_morrison(p["Re"]) * correction(
        p["Re"], p["d"], p["W"], ks, S200)) - 1) for p in unc], "x", color="k", ms=10,
        label="not converged (> 1 % left)")
    ax[2].semilogx(rs, [100 * (p["cd"] / (cd_schiller_naumann(p["Re"]) * c) - 1) for p, c in zip(rows, cs)], "s",
                   mfc="none", label="vs corrected Schiller-Naumann")
    ax[2].axhspan(-5, 5, color="0.9")
    ax[2].axhline(0.0, color="k", lw=0.5)
    ax[2].set_xlabel("Re")
    ax[2].set_ylabel("C_d error (%)")
    ax[2].legend(fontsize=8)
    png = folder / ("seed_drag_quick.png" if quick else "seed_drag.png")
    folder.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return png


# ===================================================================== cylinders
CYL_RELEASES = {"horizontal": 90.0, "tilt2": 2.0, "tilt45": 45.0}  # degrees of the axis from vertical
#: the case files' Re (on D and the Hoelzer-Sommerfeld broadside speed), density ratio and tau
#: at D = 10: Re 30 is ~21 on the MEASURED broadside speed (the side walls slow it to ~0.7 of
#: the correlation's) and ~42 on the near-vertical 2-degree release's, both inside the issue's
#: 5-50; tau 0.54 (lattice speed 0.0625 at the end-on speed, fluid Mach ~0.105 against
#: guard_mach 0.15); the earlier Re 6 case (tau 0.651) measured Re 4.2-4.3 broadside, below 5.
#: The 2-degree release's tilt growth per D settled rises only slowly with Re (0.100 at Re 6,
#: 0.126 at 10, 0.150 at 30; benchmarks/results/seed_cases.md)
CYL_CASE = {"Re": 30.0, "ratio": 2.0, "tau": 0.54}
#: the same at D = 16 (the ``*_paper.yaml`` files): tau from lattice speed 0.04 at the end-on speed (0.541)
CYL_CASE_PAPER = {"Re": 30.0, "ratio": 2.0, "tau": None}


def cylinder_case(release, D=10, ratio=2.0, Re=10.0, width=8, height=24, duration=None, tau=None):
    """Case dict of an L/D = 4 cylinder settling (walls at the sides, periodic along z).

    ``release``: a key of :data:`CYL_RELEASES` or an angle of the axis from vertical
    (degrees).  D voxels across; the fluid viscosity is chosen for Re (on D and the
    Hoelzer-Sommerfeld broadside settling speed) at the given density ratio; the fluid
    body force balances the excess weight (the box is periodic along gravity).
    """
    ang = CYL_RELEASES.get(release, release)
    ang = float(ang)
    Dm, Lm = 0.01, 0.04
    dx = Dm / D
    rho_p = ratio * RHO_F
    g = 9.81
    Ut = cylinder_settling_speed(Dm, Lm, rho_p, RHO_F, None, g, Re=Re)
    mu = RHO_F * Ut * Dm / Re
    Wm, Hm = width * Dm, height * Dm
    vp = math.pi * Dm * Dm * Lm / 4.0
    f = (rho_p - RHO_F) * vp * g / (Wm * Wm * Hm - vp)
    # axis (body z) tilted from vertical by ang about the lab x axis
    h = math.radians(ang) / 2.0
    quat = [math.cos(h), math.sin(h), 0.0, 0.0]
    if duration is None:
        # 40 D at the unbounded broadside speed: the walls (8 D = 2 L apart) slow the cylinder to
        # ~0.6-0.8 of it, and the criterion is read after 20 D settled
        duration = float(f"{40.0 * Dm / Ut:.3g}")
    if tau is None:
        # lattice speed 0.04 at the faster (end-on) settling speed: the engine's automatic tau
        # aims at a sphere's speed and a near-vertical cylinder outruns it (Mach guard at D = 6)
        U_end = cylinder_settling_speed(Dm, Lm, rho_p, RHO_F, mu, g, broadside=False)
        dt = 0.04 * dx / U_end
        tau = float(f"{0.5 + 3.0 * (mu / RHO_F) * dt / dx ** 2:.4g}")
    return {
        "domain": {"size": [Wm, Wm, Hm], "voxel_size": dx, "boundary": ["wall", "wall", "periodic"]},
        "fluid": {"density": RHO_F, "viscosity": float(f"{mu:.6g}"), "tau": float(tau),
                  "body_force": [0.0, 0.0, float(f"{f:.6g}")]},
        "gravity": [0.0, 0.0, -g],
        "particles": [{"shape": "cylinder", "diameter": Dm, "length": Lm, "density": rho_p,
                       "position": [0.5 * Wm, 0.5 * Wm, 0.75 * Hm], "quaternion": quat}],
        "time": {"duration": duration, "output_interval": float(f"{duration / 200:.3g}")},
        "method": "mem",
    }


def cylinder_settling_speed(D, L, rho_p, rho_f, mu, g=9.81, Re=None, broadside=True):
    """Terminal speed of a cylinder from Hoelzer & Sommerfeld (2008), m/s.

    With ``mu`` given: solves the force balance.  With ``Re`` given instead (Re on D):
    the speed at which that Re holds, i.e. the viscosity is implied (used to choose the
    fluid of a case)."""
    dv, phi, pp = cylinder_shape_factors(D, L, broadside)
    gp = (rho_p - rho_f) / rho_f * g
    if mu is None:
        # U^2 = 4 gp dv / (3 cd(Re_v)), Re_v = Re dv / D independent of U
        return math.sqrt(4.0 * gp * dv / (3.0 * cd_holzer_sommerfeld(Re * dv / D, phi, pp)))
    nu = mu / rho_f
    U = gp * dv * dv / (18.0 * nu)
    for _ in range(200):
        Un = math.sqrt(4.0 * gp * dv / (3.0 * cd_holzer_sommerfeld(max(U * dv / nu, 1e-12), phi, pp)))
        if abs(Un - U) < 1e-12 * Un:
            break
        U = 0.5 * (U + Un)
    return U


def axis_angle_from_horizontal(q):
    """Angle (degrees) of the body z axis from the horizontal plane, quaternions (T, 4)."""
    q = np.asarray(q, float)
    x, y = q[..., 1], q[..., 2]
    az = 1.0 - 2.0 * (x * x + y * y)  # lab z component of the body z axis
    return np.degrees(np.arcsin(np.clip(np.abs(az), 0.0, 1.0)))


CYL_COLUMNS = ("t", "x", "y", "z", "qw", "qx", "qy", "qz", "vx", "vy", "vz", "ufx", "ufy", "ufz",
               "steps", "wall_s", "cpu_s", "mach_max")


def _cyl_store(folder, rel, quick):
    return Path(folder) / f"seed_cyl_{rel}{'_quick' if quick else ''}.json"


def _dump_json(path, obj):
    import json

    tmp = path.with_suffix(f".tmp{os.getpid()}")
    tmp.write_text(json.dumps(obj))
    os.replace(tmp, path)


def run_cylinder(rel, quick=False, duration=None, threads=1, progress=False, store=None, cd=None):
    """Run one cylinder release; the trajectory is saved to ``store`` (JSON) at every
    tenth output while it runs (so that an interrupted run keeps what it reached) and at
    the end.  ``duration`` (s) overrides the case's (the trajectory up to the case's
    duration is the same run).  ``cd``: a case dict (:func:`cylinder_case`) instead of the
    case file ``config/cases/cylinder_REL.yaml``."""
    import yaml

    from lbdem.coupling.case import case_from_dict
    from lbdem.coupling.engine import CoupledSimulation

    D = 6 if quick else 10
    if cd is not None:
        D = round(cd["particles"][0]["diameter"] / cd["domain"]["voxel_size"])
    elif quick:  # coarse, narrower and shorter box, Re 6 (at D = 6, Re 10 the 2-degree release hit the Mach guard)
        cd = cylinder_case(rel, D=D, Re=6.0, width=6, height=16, duration=0.6)
    else:
        cd = yaml.safe_load((CASES / f"cylinder_{rel}.yaml").read_text())
    if duration is not None:
        cd["time"]["duration"] = float(duration)
    case = case_from_dict(cd, source=f"cylinder {rel} D={D}{' (quick)' if quick else ''}")
    print(f"cylinder {rel}: D = {D}, {cd['time']['duration']} s ...", file=sys.stderr, flush=True)
    sim = CoupledSimulation(case, progress=progress, threads=threads)
    rows = []
    t0, c0 = time.perf_counter(), time.process_time()
    doc = {"release": rel, "D_voxels": D, "quick": bool(quick), "case": cd, "columns": list(CYL_COLUMNS),
           "rows": rows, "done": False, "started": _env(), "threads": threads}

    def on_out(s):
        u = s.fluid_sums()["u_mean"] * s.dx / s.dt
        rows.append([s.time, *map(float, s.X[0]), *map(float, s.Q[0]), *map(float, s.V[0]), *map(float, u),
                     int(s.steps), time.perf_counter() - t0, time.process_time() - c0, float(s.mach_max)])
        if store is not None and len(rows) % 10 == 0:
            _dump_json(store, doc)

    on_out(sim)
    try:
        res = sim.run(on_output=on_out)
        attrs = {k: v for k, v in res.attrs.items() if isinstance(v, (int, float, str, bool, dict))}
        doc.update(done=True, attrs=attrs)
    except Exception as exc:  # a guard stopped the run: what it reached is kept
        doc.update(stopped=f"step {sim.steps}: {exc}")
        print(f"   STOPPED {doc['stopped']}", file=sys.stderr, flush=True)
    doc.update(wall_s=time.perf_counter() - t0, cpu_s=time.process_time() - c0, finished=_env(),
               n_fluid=int(sim.N - np.count_nonzero(sim.owner >= 0)), n_nodes=int(sim.N),
               dt=float(sim.dt), dx=float(sim.dx), phase_times=dict(sim.phase_times))
    if store is not None:
        _dump_json(store, doc)
    return doc


def cylinder_analysis(doc):
    """Numbers of one release from its saved trajectory (dict).

    Angle of the axis from horizontal (0 = broadside) against the settled distance (along
    the trajectory: z unwrapped over the periodic height); the settling speed is the mean
    relative speed |v_p - u_fluid| over the last 5 D settled (u_fluid the mean over the fluid
    nodes), against Hoelzer & Sommerfeld (2008) broadside and end-on (module docstring).
    Growth of the tilt from vertical (2-degree release): ``theta(s) ~ exp(sigma s / D)``
    fitted to ln(theta) where theta (from vertical) is between 1.5 x its start and 30 deg."""
    cd = doc["case"]
    cols = {c: i for i, c in enumerate(doc["columns"])}
    a = np.asarray(doc["rows"], float)
    col = lambda c: a[:, cols[c]]  # noqa: E731
    Dm, Lm = cd["particles"][0]["diameter"], cd["particles"][0]["length"]
    rho_p, mu = cd["particles"][0]["density"], cd["fluid"]["viscosity"]
    Wm, Hm = cd["domain"]["size"][0], cd["domain"]["size"][2]
    t = col("t")
    q = a[:, [cols["qw"], cols["qx"], cols["qy"], cols["qz"]]]
    ang = axis_angle_from_horizontal(q)
    # signed (positive on the side of the release): shows an overshoot through broadside
    az = 1.0 - 2.0 * (q[:, 1] ** 2 + q[:, 2] ** 2)
    signed = np.degrees(np.arcsin(np.clip(az, -1.0, 1.0))) * (1.0 if az[0] >= 0 else -1.0)
    z = np.unwrap(col("z"), period=Hm)
    s = (z[0] - z) / Dm  # settled, in D
    vrel = a[:, [cols["vx"], cols["vy"], cols["vz"]]] - a[:, [cols["ufx"], cols["ufy"], cols["ufz"]]]
    speed = np.linalg.norm(vrel, axis=1)
    last = s >= s[-1] - 5.0
    U_end = float(np.mean(speed[last])) if s[-1] > 6.0 else float(speed[-1])
    Uz_end = float(np.mean(-vrel[last, 2])) if s[-1] > 6.0 else float(-vrel[-1, 2])
    Ub = cylinder_settling_speed(Dm, Lm, rho_p, RHO_F, mu, broadside=True)
    Ue = cylinder_settling_speed(Dm, Lm, rho_p, RHO_F, mu, broadside=False)
    i20 = np.flatnonzero(s >= 20.0)
    # lateral drift and the closest approach of the cylinder to a side wall: its half extent
    # along a lab axis e is (L/2) |a.e| + (D/2) sqrt(1 - (a.e)^2), a the body z axis in the lab
    w = q[:, 0]
    ax = np.stack([2 * (q[:, 1] * q[:, 3] + w * q[:, 2]), 2 * (q[:, 2] * q[:, 3] - w * q[:, 1])], axis=1)
    half = 0.5 * Lm * np.abs(ax) + 0.5 * Dm * np.sqrt(np.clip(1.0 - ax * ax, 0.0, 1.0))
    xy = a[:, [cols["x"], cols["y"]]]
    gap = float(np.min(np.minimum(xy - half, Wm - xy - half)))
    tilt = 90.0 - ang  # from vertical
    sigma = None
    if tilt[0] < 10.0:
        m = (tilt > 1.5 * tilt[0]) & (tilt < 30.0)
        if np.count_nonzero(m) >= 5:
            sigma = float(np.polyfit(s[m], np.log(np.radians(tilt[m])), 1)[0])
    steps = int(col("steps")[-1])
    wall, cpu = float(col("wall_s")[-1]), float(col("cpu_s")[-1])
    nf = doc.get("n_fluid")
    if not nf:  # a run stopped before its end: the box less the cylinder's volume, in voxels
        dx = cd["domain"]["voxel_size"]
        nf = (round(Wm / dx) ** 2 * round(Hm / dx)) - math.pi * Dm * Dm * Lm / 4.0 / dx ** 3
    return {
        "t": t, "ang": ang, "signed": signed, "s": s, "overshoot": float(max(0.0, -np.min(signed))), "speed": speed, "a0": float(ang[0]), "a_end": float(ang[-1]),
        "a20": float(ang[i20[0]]) if i20.size else None, "t20": float(t[i20[0]]) if i20.size else None,
        "max_dev": float(np.max(np.abs(ang - ang[0]))), "settled": float(s[-1]), "U_end": U_end,
        "Uz_end": Uz_end, "Re_end": RHO_F * U_end * Dm / mu, "U_hs_broad": Ub, "U_hs_end": Ue,
        "drift_D": float(np.max(np.linalg.norm(xy - xy[0], axis=1)) / Dm), "wall_gap_D": gap / Dm,
        "sigma": sigma, "D": Dm, "steps": steps, "wall": wall, "cpu": cpu, "done": bool(doc.get("done")),
        "stopped": doc.get("stopped", ""), "mach": float(col("mach_max")[-1]),
        "mlups_sweep": (doc.get("attrs") or {}).get("mlups"),
        "mlups_cpu": nf * steps / cpu / 1e6 if nf and cpu > 0 else float("nan"),
        "mlups_wall": nf * steps / wall / 1e6 if nf and wall > 0 else float("nan"),
        "nodes": doc.get("n_nodes"), "finished": doc.get("finished", doc.get("started")),
    }


def cylinders(args):
    quick = args.quick
    folder = Path(args.out).parent
    rels = args.release or list(CYL_RELEASES)
    if not args.report:
        for rel in rels:
            cd, store = None, _cyl_store(folder, rel, quick)
            if args.re is not None:  # a variant of the case files (sigma probes): its own trajectory file
                cd = cylinder_case(rel, Re=args.re, ratio=args.ratio, tau=args.tau)
                tag = args.tag or f"re{args.re:g}_ratio{args.ratio:g}"
                store = folder / f"seed_cyl_{rel}_{tag}.json"
            run_cylinder(rel, quick=quick, duration=args.duration, threads=args.threads,
                         progress=not args.quiet, store=store, cd=cd)
    import json

    docs = {}
    for rel in CYL_RELEASES:
        p = _cyl_store(folder, rel, quick)
        if p.exists():
            docs[rel] = json.loads(p.read_text())
    if not quick:  # variants and earlier case files, kept beside (seed_cyl_REL_TAG.json)
        for p in sorted(folder.glob("seed_cyl_*_*.json")):
            key = p.stem[len("seed_cyl_"):]
            if key not in docs and not key.endswith("_quick"):
                docs[key] = json.loads(p.read_text())
    write_section(Path(args.out), "cylinders-quick" if quick else "cylinders",
                  cylinders_markdown(docs, args, 6 if quick else 10, folder))


def cylinders_markdown(docs, args, D, folder):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    quick = args.quick
    q = " (QUICK VARIANT)" if quick else ""
    out = [f"## Cylinder L/D = 4 settling{q}", "",
           f"Command: `python3 benchmarks/seed_cases.py cylinders{' --quick' if quick else ''} --release REL "
           "[--duration S]` per release (trajectory saved to `seed_cyl_REL.json` as it runs), then "
           f"`cylinders{' --quick' if quick else ''} --report`; D = {D} voxels; report {_env()}.", "",
           "Angle = axis from horizontal (0 = broadside); settled distance along the trajectory (z "
           "unwrapped over the periodic height), in D. Criteria (issue 10): horizontal keeps its "
           "orientation within 2 deg; the 2- and 45-degree releases within 10 deg of horizontal after "
           "20 D. Settling speed |v_p - u_fluid| averaged over the last 5 D against Hoelzer & Sommerfeld "
           "(2008) unbounded (broadside / end-on; formula in `lbdem.references.cd_holzer_sommerfeld`); "
           "reported, not asserted (the box is 8 D = 2 L wide: a wall effect is expected).", "",
           "| release | case Re (D, HS broadside) / density ratio | tau | angle start -> end (deg) | at 20 D settled (deg, t) | criterion | max change (deg) | "
           "overshoot through broadside (deg) | "
           "settled (D) | tilt growth sigma (per D) | |v_rel| last 5 D (m/s) | HS broadside / end-on (m/s) | "
           "ratio to broadside | Re (D) | lateral drift (D) / closest wall gap (D) | max Mach | steps | "
           "wall / cpu (s) | MLUPS (LB sweep on wall time; whole step on cpu time) | state |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for rel, doc in docs.items():
        r = cylinder_analysis(doc)
        ax1.plot(r["t"], r["signed"], label=rel)
        ax2.plot(r["s"], r["signed"], label=rel)
        if rel.startswith("horizontal"):
            crit = f"{'PASS' if r['max_dev'] <= 2.0 else 'FAIL'} (change <= 2 deg)"
        elif r["a20"] is None:
            crit = "not decided (settled < 20 D)"
        else:
            crit = f"{'PASS' if r['a20'] <= 10.0 else 'FAIL'} (<= 10 deg at 20 D)"
        a20 = "n/a" if r["a20"] is None else f"{r['a20']:.1f} at {r['t20']:.3g} s"
        sig = "-" if r["sigma"] is None else f"{r['sigma']:.3f} (e-fold {1 / r['sigma']:.1f} D)"
        ms = "-" if r["mlups_sweep"] is None else f"{r['mlups_sweep']:.1f}"
        state = "done" if r["done"] else (f"stopped: {r['stopped']}" if r["stopped"] else "running/interrupted")
        out.append(
            f"| {rel} | {RHO_F * r['U_hs_broad'] * r['D'] / doc['case']['fluid']['viscosity']:.3g} / "
            f"{doc['case']['particles'][0]['density'] / doc['case']['fluid']['density']:g} | {doc['case']['fluid']['tau']:.4g} | {r['a0']:.1f} -> {r['a_end']:.1f} | {a20} | {crit} | {r['max_dev']:.2f} | {r['overshoot']:.1f} | {r['settled']:.1f} | "
            f"{sig} | {r['U_end']:.4g} | {r['U_hs_broad']:.4g} / {r['U_hs_end']:.4g} | "
            f"{r['U_end'] / r['U_hs_broad']:.3f} | {r['Re_end']:.3g} | {r['drift_D']:.2f} / {r['wall_gap_D']:.2f} | "
            f"{r['mach']:.3f} | {r['steps']} | {r['wall']:.0f} / {r['cpu']:.0f} | {ms}; {r['mlups_cpu']:.1f} | "
            f"{state}, {r['finished']} |")
    for a in (ax1, ax2):
        a.axhline(10.0, color="0.6", ls=":", lw=1)
        a.axhline(-10.0, color="0.6", ls=":", lw=1)
        a.set_ylabel("axis from horizontal (deg; < 0: past broadside)")
        a.legend()
    ax1.set_xlabel("t (s)")
    ax2.set_xlabel("settled distance (D)")
    ax2.axvline(20.0, color="0.6", ls="--", lw=1)
    png = folder / ("seed_cylinders_quick.png" if quick else "seed_cylinders.png")
    tmp = png.with_name(png.stem + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    os.replace(tmp, png)
    plt.close(fig)
    out += ["", f"![cylinder angle against time]({png.name})", ""]
    return "\n".join(out)


# ===================================================================== packing
#: the comparison's scenes, seeds and grain count (benchmarks/seed_packing.yaml: 320 grains in a
#: 6 d laterally periodic box make a bed ~8.3 d tall; 280 made only 7.3 d)
PACK_SCENES = ("vacuum", "fluid", "plug")
PACK_SEEDS = (1, 2, 3)
PACK_GRAINS = 320
PACK_RUNS = "runs/seed_sand"
#: margin of the central region from the floor and the free surface, mean grain diameters
PACK_MARGIN_D = 2.0


def packing_commands(seeds=PACK_SEEDS, grains=PACK_GRAINS, runs=PACK_RUNS, scenes=PACK_SCENES):
    """The commands of the packing comparison (library, then pack and voxelise per scene and seed)."""
    r = runs
    cmds = [f"lbdem synth --case sand-300 --out {r}/synth",
            f"lbdem segment {r}/synth/stack.tif --container none --out {r}/seg.h5",
            f"lbdem grains {r}/seg.h5 --out {r}/library.h5"]
    for scene in scenes:
        for s in seeds:
            cmds.append(f"lbdem pack {r}/library.h5 --scene {scene} --seed {s} --count {grains} "
                        f"--config benchmarks/seed_packing.yaml --out {r}/{scene}_s{s}.h5")
            cmds.append(f"lbdem voxelise {r}/{scene}_s{s}.h5 --voxel-size-from {r}/seg.h5 "
                        f"--out {r}/{scene}_s{s}_bed.nc --profile {r}/{scene}_s{s}_profile.nc")
    return cmds


def central_porosity_periodic(z_rel, porosity_z, bed_height, d, margin_d=PACK_MARGIN_D):
    """Central-region porosity of a laterally periodic bed.

    A laterally periodic box has no side wall, so every column is central; the region
    is the slices from ``margin_d`` grain diameters above the floor to ``margin_d``
    below the free surface (``lbdem.analysis`` bed height), the mean of their slice
    porosities (every slice has the same sample area).

    Parameters
    ----------
    z_rel : (nz,) array
        Slice centres above the floor, m.
    porosity_z : (nz,) array
        Porosity of each slice over the whole cross-section.
    bed_height : float
        m.
    d : float
        Mean grain diameter, m.
    margin_d : float
        Margin in grain diameters.

    Returns
    -------
    float or None
        None where the bed is shorter than two margins.

    Examples
    --------
    >>> z = (np.arange(100) + 0.5) * 1e-4
    >>> por = np.where(z < 2e-3, 0.5, 0.4)
    >>> round(central_porosity_periodic(z, por, 1e-2, 1e-3), 3)
    0.4
    """
    m = margin_d * d
    sel = (np.asarray(z_rel) >= m) & (np.asarray(z_rel) <= bed_height - m)
    if not sel.any():
        return None
    return float(np.mean(np.asarray(porosity_z)[sel]))


def packing_run(runs, scene, seed):
    """One pack of the comparison: settings of ``{scene}_s{seed}.h5`` and its profile, or None."""
    import xarray as xr

    from lbdem.packing import read_packing

    h5 = Path(runs) / f"{scene}_s{seed}.h5"
    prof = Path(runs) / f"{scene}_s{seed}_profile.nc"
    if not (h5.exists() and prof.exists()):
        return None
    p = read_packing(h5)
    st = p.settings
    d = float(np.mean(p.diameters()))
    with xr.open_dataset(prof) as ds:
        H = float(ds.attrs["bed_height"])
        z_rel = ds["z_norm"].values * H
        por = ds["porosity_z"].values.astype(float)
        mean_por = float(ds.attrs["mean_porosity"])
        lbdem_central = ds.attrs.get("central_porosity")
    c = st.get("container", {})
    box = [float(c["hi"][a]) - float(c["lo"][a]) for a in range(2)] if "hi" in c else [float("nan")] * 2
    return {"scene": scene, "seed": seed, "grains": int(p.n_particles), "d": d, "box": box,
            "bed_height": H, "z_rel": z_rel, "porosity_z": por, "mean_porosity": mean_por,
            "central": central_porosity_periodic(z_rel, por, H, d),
            "central_lbdem": None if lbdem_central is None else float(lbdem_central),
            "dt": float(st.get("dt", float("nan"))), "steps": int(st.get("steps", 0)),
            "time": float(p.time), "stop": st.get("stop_reason"), "groups": st.get("groups"),
            # the stepping clock summed over a resumed pack's pieces (wall_time_s: the last piece)
            "wall": float(st.get("engine_stats", {}).get("wall_seconds",
                                                         st.get("wall_time_s", st.get("wall_time_run_s", float("nan"))))),
            "E": st.get("youngs_modulus_Pa"), "overlap_over_d": st.get("final_max_overlap_over_d"),
            "u_over_umf": st.get("u_over_umf"), "fluid_split": st.get("time_split") or st.get("fluid_time_split")}


def packing_stats(rows):
    """Per scene: ``n``, mean central porosity and its seed-to-seed standard deviation."""
    out = {}
    for scene in PACK_SCENES:
        v = [r["central"] for r in rows if r["scene"] == scene and r["central"] is not None]
        if v:
            out[scene] = {"n": len(v), "mean": float(np.mean(v)),
                          "std": float(np.std(v, ddof=1)) if len(v) > 1 else float("nan")}
    return out


def packing_trend(stats):
    """The seed study's trend (vacuum densest) per other scene: asserted where the difference
    exceeds twice the scatter (the larger seed-to-seed standard deviation of the two), else
    reported.  Returns ``[(scene, difference, scatter, verdict)]``."""
    out = []
    v = stats.get("vacuum")
    for scene in ("fluid", "plug"):
        o = stats.get(scene)
        if v is None or o is None:
            continue
        diff = o["mean"] - v["mean"]
        sds = [x for x in (v["std"], o["std"]) if np.isfinite(x)]
        s = max(sds) if sds else float("nan")
        if not np.isfinite(s):
            verdict = "reported (one seed: no scatter)"
        elif abs(diff) > 2 * s:
            verdict = "PASS (vacuum denser)" if diff > 0 else "FAIL (vacuum looser)"
        else:
            verdict = "reported (|difference| <= 2 x scatter)"
        out.append((scene, diff, s, verdict))
    return out


def plot_packing(rows, folder):
    """Porosity profiles of the scenes side by side (one panel each, every seed), PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lbdem.references import SEED_STUDY_SAND_POROSITY

    scenes = [s for s in PACK_SCENES if any(r["scene"] == s for r in rows)]
    fig, axes = plt.subplots(1, len(scenes), figsize=(3.6 * len(scenes), 4.6), sharey=True, squeeze=False)
    for ax, scene in zip(axes[0], scenes):
        for r in (r for r in rows if r["scene"] == scene):
            zd = r["z_rel"] / r["d"]
            keep = zd <= r["bed_height"] / r["d"] + 1.0
            ax.plot(r["porosity_z"][keep], zd[keep], lw=0.9, label=f"seed {r['seed']}: central {r['central']:.3f}"
                    if r["central"] is not None else f"seed {r['seed']}")
            m = PACK_MARGIN_D
            ax.axhspan(m, r["bed_height"] / r["d"] - m, color="0.9", zorder=0)
        ax.axvline(SEED_STUDY_SAND_POROSITY[scene], color="k", ls="--", lw=0.8, label="seed study (central)")
        ax.set_title(scene)
        ax.set_xlabel("porosity of the slice")
        ax.set_xlim(0.2, 1.0)
        ax.legend(fontsize=7, loc="upper right")
    axes[0][0].set_ylabel("height above the floor / mean d (grey: central region)")
    fig.tight_layout()
    png = Path(folder) / "seed_packing_profiles.png"
    tmp = png.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)
    os.replace(tmp, png)
    plt.close(fig)
    return png


def _levers_text(path):
    """The lever measurements kept in ``seed_packing_levers.json`` (written by hand from the
    runs it names) as markdown lines, or []."""
    import json

    if not path.exists():
        return []
    doc = json.loads(path.read_text())
    out = ["### What made the pour affordable (measured)", ""] + [f"* {t}" for t in doc.get("levers", [])]
    if doc.get("sensitivity"):
        out += ["", "Stiffness and cadence on 100-grain pours (box 1.725 mm, 5.9 mean d of these grains; bed ~3 d, so "
                "the porosity is the mean over the bed height; wall times on the shared machine at load 2-16; `"
                + doc.get("sensitivity_command", "") + "`):", "",
                "| run | E (Pa) | max interval (s) | dt (s) | groups interval (ms, median) | steps | sim. time (s) "
                "| wall (s) | mean porosity | max overlap / d |", "|---|---|---|---|---|---|---|---|---|---|"]
        for r in doc["sensitivity"]:
            out.append(f"| {r['name']} | {r['E']:.3g} | {r['max_interval']:g} | {r['dt']:.3g} | "
                       f"{r['interval_ms']:.0f} | {r['steps']} | {r['t_end']:.3f} | {r['wall']:.0f} | "
                       f"{r['mean_porosity']:.4f} | {100 * r['overlap_over_d']:.2f} % |")
        if doc.get("sensitivity_note"):
            out += ["", doc["sensitivity_note"]]
    for key, title in (("cost", "Cost of the comparison (measured step costs, estimate)"),
                       ("fluid", "The fluid-scene pack (measured)")):
        if doc.get(key):
            out += ["", f"### {title}", ""] + [f"* {t}" for t in doc[key]]
    return out + [""]


def _fluid_cost_text(runs):
    """Markdown lines: the fluid-scene packs' cost, split into fluid, coupling and DEM."""
    from lbdem.packing import read_packing

    out = []
    for s in PACK_SEEDS:
        h5 = Path(runs) / f"fluid_s{s}.h5"
        if not h5.exists():
            continue
        pk = read_packing(h5)
        st = pk.settings
        f = st.get("fluid", {})
        ph = f.get("time_fluid_phases_s", {})
        es = st.get("engine_stats", {})
        total = float(es.get("wall_seconds", st.get("wall_time_run_s", float("nan"))))
        sweep = float(ph.get("lb_sweep", 0.0))
        links = float(ph.get("boundary", 0.0))
        mapping = float(ph.get("mapping", 0.0)) + float(ph.get("refill", 0.0))
        coup = float(f.get("time_coupling_s", 0.0))
        fluid = float(f.get("time_fluid_s", 0.0))
        dem = total - fluid - coup
        mlups = f.get("node_steps", 0) / sweep / 1e6 if sweep > 0 else float("nan")
        cores = _cores_used(Path(runs) / f"fluid_s{s}.log", f"fluid s{s}")
        thr = f.get("lb_threads_max")
        if not out:
            out = ["### The fluid-scene packs: cost", "",
                   "Wall seconds of the run (the DEM's stepping clock, resumed runs included), split into the LB "
                   "sweep, the links pass (moving bounce-back, momentum exchange), mapping + refill, the scene's "
                   "hand-over (state in, force out, rebuilds at group insertions) and the DEM (contacts, "
                   "integration). Cores used = user / wall seconds of the last `lbdem pack` command of the pack "
                   "(`/usr/bin/time` in its log; numba compilation included; of a resumed pack its last piece "
                   "only); LB threads = the "
                   "most numba threads an LB step had (`fluid.threads`; '-': not recorded by the code that ran "
                   "the pack, see the measured-runs notes below).", "",
                   "| seed | wall (s) | LB sweep | links | mapping + refill | hand-over | DEM | cores used | LB threads "
                   "| LB steps | DEM steps "
                   "per LB step | voxels per d | tau | lattice (largest) | MLUPS (sweep) | grain-steps static "
                   "/ held | lattice Mach max |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        lat = f.get("lattice_max", [0, 0, 0])
        lbs = max(int(f.get("lb_steps", 0)), 1)
        out.append(f"| {s} | {total:.0f} | {sweep:.0f} | {links:.0f} | {mapping:.0f} | {coup:.0f} | {dem:.0f} | "
                   f"{cores} | {thr if thr else '-'} | {f.get('lb_steps', 0)} | {f.get('dem_substeps', '')} | {f.get('voxels_per_diameter', 0):.2f} | "
                   f"{f.get('tau', 0):.4f} | {lat[0]} x {lat[1]} x {lat[2]} | {mlups:.1f} | "
                   f"{f.get('static_grain_steps', 0) / (lbs * pk.n_particles or 1):.2f} / "
                   f"{f.get('held_grain_steps', 0) / (lbs * pk.n_particles or 1):.2f} | "
                   f"{f.get('mach_max', 0):.3f} |")
    if out:
        out += ["", "(static / held: grain-steps as static walls / held at their last mapped pose, over LB steps x "
                "grains at the end.)", ""]
    return out


def _cores_used(log, tag):
    """'cpu / wall' of a pack from the `/usr/bin/time` line ('TAG W s wall U s user ...') in its
    log (the last one; a resumed pack's earlier pieces are not counted), '-' without one."""
    import re

    if not Path(log).exists():
        return "-"
    m = re.findall(rf"^{re.escape(tag)} ([0-9.]+) s wall ([0-9.]+) s user", Path(log).read_text(), re.M)
    if not m:
        return "-"
    w, u = (float(x) for x in m[-1])
    return f"{u / w:.2f} ({u:.0f} / {w:.0f} s)" if w > 0 else "-"


#: the control of the sleeping grains: vacuum packs of the same seeds without them
#: (``lbdem pack ... --sleep-depth off``), files ``vacuumNS_s{seed}.h5`` beside the packs
SLEEP_CONTROL = "vacuumNS"


def _sleep_control_text(runs, rows):
    """Markdown lines: the vacuum packs without sleeping grains against those with, per seed."""
    ctl = [r for s in PACK_SEEDS if (r := packing_run(runs, SLEEP_CONTROL, s)) is not None]
    if not ctl:
        return []
    out = ["### Sleeping grains: the vacuum packs again without them (control)", "",
           "Same seeds and settings, `--sleep-depth off` (every grain integrated to the end).  The seed's "
           "trajectory diverges either way (a different contact history), so the per-seed difference is not the "
           "bias; the mean over the seeds against the seed-to-seed scatter is.", "",
           "| seed | central, asleep at 2 d | central, no sleeping | difference | mean porosity, asleep / not | "
           "steps | wall (s), asleep / not |", "|---|---|---|---|---|---|---|"]
    diffs = []
    for c in ctl:
        a = next((r for r in rows if r["scene"] == "vacuum" and r["seed"] == c["seed"]), None)
        if a is None or a["central"] is None or c["central"] is None:
            continue
        d = a["central"] - c["central"]
        diffs.append(d)
        out.append(f"| {c['seed']} | {a['central']:.4f} | {c['central']:.4f} | {d:+.4f} | "
                   f"{a['mean_porosity']:.4f} / {c['mean_porosity']:.4f} | {a['steps']} / {c['steps']} | "
                   f"{a['wall']:.0f} / {c['wall']:.0f} |")
    if diffs:
        sd = float(np.std(diffs, ddof=1)) if len(diffs) > 1 else float("nan")
        out += ["", f"Mean difference (asleep - not) {np.mean(diffs):+.4f} over {len(diffs)} seed(s)"
                + (f", std {sd:.4f}" if np.isfinite(sd) else "") + ".", ""]
    return out + [""]


def packing(args):
    from lbdem.references import SEED_STUDY_SAND_POROSITY

    runs = Path(args.runs)
    if args.dry_run:
        print("\n".join(packing_commands(grains=args.grains, runs=args.runs)))
        return
    rows = [r for sc in PACK_SCENES for s in PACK_SEEDS if (r := packing_run(runs, sc, s)) is not None]
    out_md = Path(args.out)
    text = ["## Packing comparison (vacuum / LBM fluid / plug flow)", "",
            f"{_env()}.  {args.grains} whole grains of a sand-300 library (`pack --count`), 2650 kg/m^3 in "
            "water at 20 C, laterally periodic box 6 mean diameters wide, groups of ten "
            "(benchmarks/seed_packing.yaml, whose comments give the settings that differ from the engine "
            "defaults and why: the next group when the last is slower than 0.3 sqrt(g d); friction 0.5 and "
            "rolling friction 0.1; resting grains 2 mean d below the lowest moving grain asleep until the last "
            "group is in; the fluid at 10 voxels per mean d, tau 0.6); one numba thread "
            "per pack, two packs side by side on the shared 2-core machine (load in the line above), except "
            "where the fluid packs' cost table says otherwise (cores used).  "
            f"Central region: every column (no side wall in a periodic box), slices {PACK_MARGIN_D:g} mean "
            "diameters above the floor and below the free surface (lbdem.analysis bed height); `lbdem "
            "profile`'s own central porosity also cuts 2 d at the periodic sides (column 'lbdem central').", ""]
    if rows:
        text += ["| scene | seed | grains | box (mm) | bed height / d | mean porosity | central porosity | "
                 "lbdem central | stop | sim. time (s) | steps (dt) | wall (s; a resumed pack's pieces summed) | max overlap / d |",
                 "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in rows:
            cen = f"{r['central']:.4f}" if r["central"] is not None else "n/a"
            lc = f"{r['central_lbdem']:.4f}" if r["central_lbdem"] is not None else "n/a"
            ov = r["overlap_over_d"]
            text.append(f"| {r['scene']} | {r['seed']} | {r['grains']} | {1e3 * r['box'][0]:.3f} | "
                        f"{r['bed_height'] / r['d']:.2f} | {r['mean_porosity']:.4f} | {cen} | {lc} | {r['stop']} | "
                        f"{r['time']:.3f} | {r['steps']} ({r['dt']:.3g} s) | {r['wall']:.0f} | "
                        f"{'' if ov is None else f'{100 * ov:.2f} %'} |")
        stats = packing_stats(rows)
        text += ["", "| scene | packs | central porosity, mean | seed-to-seed std | seed study |",
                 "|---|---|---|---|---|"]
        for scene in PACK_SCENES:
            s = stats.get(scene)
            ref = SEED_STUDY_SAND_POROSITY[scene]
            if s is None:
                text.append(f"| {scene} | 0 | not run | | {ref:.3f} |")
            else:
                sd = f"{s['std']:.4f}" if np.isfinite(s["std"]) else "(one seed)"
                text.append(f"| {scene} | {s['n']} | {s['mean']:.4f} | {sd} | {ref:.3f} |")
        tr = packing_trend(stats)
        if tr:
            text += ["", "Trend of the seed study (vacuum densest), asserted where the difference exceeds "
                     "twice the scatter (the larger seed-to-seed std of the two scenes), reported otherwise:", ""]
            text += [f"* {sc} - vacuum: {d:+.4f} (scatter {s:.4f}): {v}" for sc, d, s, v in tr]
        png = plot_packing(rows, out_md.parent)
        text += ["", f"![porosity profiles of the packs]({png.name})", ""]
    else:
        text += [f"NOT RUN: no finished pack in {runs} (the commands below).", ""]
    text += _fluid_cost_text(runs)
    text += _sleep_control_text(runs, rows)
    missing = [f"{sc} s{s}" for sc in PACK_SCENES for s in PACK_SEEDS
               if not any(r["scene"] == sc and r["seed"] == s for r in rows)]
    if missing:
        text += ["Not run: " + ", ".join(missing) + (f" ({args.note})" if args.note else "") + ".", ""]
    text += _levers_text(out_md.parent / "seed_packing_levers.json")
    text += ["Commands:", "", "```"] + packing_commands(grains=args.grains) + ["```", ""]
    write_section(out_md, "packing", "\n".join(text))


# ===================================================================== files and output
def case_files():
    """{file name: (header, case dict)} of the seed cases."""
    out = {}
    for Re in sorted(set(RE_POINTS) | set(RE_POINTS_D10)):
        for paper, d in ((False, 10), (True, 20)):
            if (paper and Re not in RE_POINTS) or (not paper and Re not in RE_POINTS_D10):
                continue
            u, nu, tau = upflow_numbers(Re, d)
            name = f"sphere_upflow_{_name(Re)}{'_paper' if paper else ''}.yaml"
            hdr = (f"Seed study: fixed sphere (d = 0.02 m = {d} voxels) in upward flow at Re ~ {Re:g}, box "
                   f"{6 * d} x {6 * d} x {25 * d} voxels periodic on all faces, driven by fluid.body_force "
                   f"(aimed at Re with Schiller-Naumann and a rough confinement guess); lattice speed "
                   f"{u:.3g}, tau {tau:.4g}.\nFrom rest a periodic box spins up with the time constant rho U / f: "
                   "`duration` is 5 of them ({steps} LB steps; hours at Re >= 20).\n"
                   "benchmarks/seed_cases.py drag runs the same case started at the expected flow (steady in "
                   "~10^4 steps) and measures drag, C_d and the confinement.\nThe Galilean-equivalent "
                   "moving-sphere form (seed_cases.upflow_case(frame='moving')) starts at the relative flow "
                   "but stops on the Mach guard at tau < 0.6 (engine, 2026-12-17)."
                   + ("\nFULL SEED SIZE: hours, not for CI." if paper else ""))
            case = upflow_case(Re, d)
            bf = case["fluid"]["body_force"][2]
            spin = 5.0 * RHO_F * U_SCALE / bf  # ~5 time constants rho U / f of the spin-up from rest
            dt = nu * (D_SPHERE / d) ** 2 / (case["fluid"]["viscosity"] / RHO_F)
            case["time"] = {"duration": float(f"{spin:.3g}"), "output_interval": float(f"{spin / 100:.3g}")}
            hdr = hdr.format(steps=f"{spin / dt:.2g}")
            out[name] = (hdr, case)
    for rel, ang in CYL_RELEASES.items():
        for paper, D in ((False, 10), (True, 16)):
            name = f"cylinder_{rel}{'_paper' if paper else ''}.yaml"
            c = CYL_CASE_PAPER if paper else CYL_CASE
            case = cylinder_case(rel, D=D, Re=c["Re"], ratio=c["ratio"], tau=c["tau"])
            hdr = (f"L/D = 4 cylinder (D = {D} voxels) settling from rest, axis {ang:g} deg from vertical; "
                   f"density ratio {c['ratio']:g}, Re ~ {c['Re']:g} on D and the Hoelzer-Sommerfeld broadside speed "
                   f"(~0.7 of it measured in this box); tau {case['fluid']['tau']:g} "
                   + ("(lattice speed 0.04 at the end-on speed)" if c["tau"] is None else
                      "(lattice speed 0.0625 at the end-on speed)")
                   + "; walls at the sides (8 D), periodic along z (24 D) with a body force balancing the excess "
                   "weight; duration 40 D at the unbounded broadside speed (the criterion is read at 20 D settled, "
                   "the walls slow it)."
                   + ("\nSeed-like resolution: hours." if paper else
                      "\nRe 30, not 6: Re 6 measured 4.2-4.3 on the settling speed (below the issue's 5); "
                      "benchmarks/results/seed_cases.md."))
            out[name] = (hdr, case)
    return out


def write_cases(args):
    import yaml

    for name, (hdr, d) in case_files().items():
        if args.drag_only and not name.startswith("sphere_upflow_"):
            continue
        text = "".join(f"# {line}\n" for line in hdr.splitlines()) + yaml.safe_dump(d, sort_keys=False, default_flow_style=None)
        path = CASES / name
        tmp = path.with_suffix(".tmp")
        tmp.write_text(text)
        os.replace(tmp, path)
        print(path.relative_to(ROOT))


def _env():
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = float("nan")
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                             text=True).stdout.strip()
    except OSError:
        rev = "?"
    return f"{_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC, {platform.node()}, load {load:.1f}, git {rev}"


def write_section(path, key, text):
    """Replace (or append) the section ``key`` of the results file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    begin, end = f"<!-- {key} -->", f"<!-- /{key} -->"
    old = path.read_text() if path.exists() else "# The seed study's coupled cases (issue 10)\n\n"
    block = f"{begin}\n{text}\n{end}\n"
    if begin in old and end in old:
        a = old.index(begin)
        b = old.index(end) + len(end) + 1
        new = old[:a] + block + old[b:]
    else:
        new = old.rstrip("\n") + "\n\n" + block
    tmp = path.with_suffix(".tmp")
    tmp.write_text(new)
    os.replace(tmp, path)
    print(f"wrote {path} [{key}]")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("mode", choices=("cases", "drag", "cylinders", "packing"))
    ap.add_argument("--quick", action="store_true", help="coarse variant (minutes)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--tol", type=float, default=1e-3, help="steady state: C_d change between windows")
    ap.add_argument("--max-steps", type=int, default=None,
                    help="cap on LB steps per drag point (default cap: 6 H / U or W^2 / nu, the larger)")
    ap.add_argument("--frame", choices=("fixed", "moving"), default="fixed",
                    help="drag: fixed sphere started at the expected flow (default), or the case files' "
                    "moving-sphere form")
    ap.add_argument("--fresh", action="store_true", help="drag: ignore the saved points")
    ap.add_argument("--run", action="append", metavar="RE,D,W,H",
                    help="drag: run (and save) only this point; repeatable; no report")
    ap.add_argument("--queue", metavar="FILE",
                    help="drag: run points taken one by one from FILE (lines 'RE,D,W,H [window=N] "
                    "[max_steps=N] [label=L]'); several runners may share it")
    ap.add_argument("--label", default="point", help="drag --run: label stored with the point")
    ap.add_argument("--checkpoint-dir", default=None, metavar="DIR",
                    help="drag: keep a restart file per running point in DIR (a rerun of the same point "
                    "continues from it; removed when the point converges or a guard stops it, kept at "
                    "the step cap)")
    ap.add_argument("--checkpoint-every", type=float, default=600.0, metavar="S",
                    help="drag --checkpoint-dir: wall seconds between restart files (default 600)")
    ap.add_argument("--report", action="store_true",
                    help="drag / cylinders: write the tables from the saved points / trajectories only")
    ap.add_argument("--release", action="append", choices=tuple(CYL_RELEASES),
                    help="cylinders: run only this release (repeatable); the report covers every saved one")
    ap.add_argument("--duration", type=float, default=None,
                    help="cylinders: simulated seconds (overrides the case file's)")
    ap.add_argument("--re", type=float, default=None,
                    help="cylinders: run cylinder_case(REL, Re=RE, ratio=--ratio, tau=--tau) instead of the "
                    "case file (Re on D and the correlation's broadside speed), saved as seed_cyl_REL_TAG.json")
    ap.add_argument("--ratio", type=float, default=2.0, help="cylinders --re: density ratio")
    ap.add_argument("--tau", type=float, default=None,
                    help="cylinders --re: tau (default: lattice speed 0.04 at the end-on speed)")
    ap.add_argument("--tag", default=None, help="cylinders --re: name of the trajectory (default reRE_ratioR)")
    ap.add_argument("--grains", type=int, default=PACK_GRAINS, help="packing: grains per pack")
    ap.add_argument("--runs", default=PACK_RUNS, help="packing: folder of the packs (SCENE_sSEED.h5, _profile.nc)")
    ap.add_argument("--note", default="", help="packing: why the missing packs were not run")
    ap.add_argument("--dry-run", action="store_true")
    ap.add_argument("--drag-only", action="store_true", help="cases: write the sphere_upflow_* files only")
    ap.add_argument("--quiet", action="store_true")
    ap.add_argument("--out", default=str(RESULTS / "seed_cases.md"))
    args = ap.parse_args(argv)
    {"cases": write_cases, "drag": drag, "cylinders": cylinders, "packing": packing}[args.mode](args)


if __name__ == "__main__":
    main()

"""Where the time of the seed comparison's fluid-scene pack goes (issue 10).

Runs the comparison's pack in-process (``run_scene``: what ``lbdem pack LIBRARY --scene fluid
--seed S --count N --config benchmarks/seed_packing.yaml`` runs), short (``--count``, ``--t-max``),
with the fluid settings given here, and splits its CPU time (``time.process_time``: the machine is
shared, wall times are not the cost) per LB step into

* fluid: the LB sweep (engine phase ``lb_sweep``);
* coupling: mapping + refill + boundary links / momentum exchange (engine phases ``mapping``,
  ``refill``, ``boundary``, ``diagnostics``), the scene's hand-over per LB step (state in,
  force out, hold test) and the rebuilds at each group insertion;
* hook: the scene's external-force hook on the DEM steps between LB steps (Python overhead);
* DEM: the rest of the run's CPU time (contacts, integration; ``n_sub`` DEM steps per LB step).

Also the lattice (largest), MLUPS of the sweep (CPU time), the lattice Mach number at the largest
grain speed seen, and the simulated time per group (insertion times).  Prints one JSON line per run
and, with ``--md``, a markdown table row per run.

Example::

    NUMBA_NUM_THREADS=1 python3 benchmarks/fluid_pack_cost.py --count 30 --t-max 0.15 --tau 0.6
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import types

import numpy as np
import yaml

ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
ap.add_argument("--lib", default="/work/packs/library.h5")
ap.add_argument("--config", default=os.path.join(os.path.dirname(__file__), "seed_packing.yaml"))
ap.add_argument("--count", type=int, default=30)
ap.add_argument("--seed", type=int, default=1)
ap.add_argument("--tau", default="auto", help="'auto' (the scene's automatic tau) or a number")
ap.add_argument("--vpd", type=float, default=None, help="fluid.voxels_per_diameter (default: the yaml's)")
ap.add_argument("--t-max", type=float, default=0.15, help="simulated seconds (stop.t_max)")
ap.add_argument("--set", action="append", default=[], help="a.b=value (yaml) over the config")
ap.add_argument("--md", default=None, help="append a markdown row to this file")
ap.add_argument("--late", default=None,
                help="instead of the pour: a packing checkpoint (its grains the bed, the last ten lifted)")
ap.add_argument("--late-steps", type=int, default=150, help="LB steps of --late")
ap.add_argument("--late-lift", type=float, default=1.0e-3, help="m the last ten grains are lifted (--late)")
ap.add_argument("--precision", default="float64", help="fluid.precision of --settle")
ap.add_argument("--map-pass", action="store_true",
                help="with --late: the wall time of one mapping with every grain moved (+-0.02 voxel in x per "
                     "call) with and without the parallel centre-inside pass (engine._inside_pass), interleaved, "
                     "at 1 and all numba threads (function map_pass)")
ap.add_argument("--dem-hook", default=None, help="a packing checkpoint: the DEM's cost per step on its bed "
                "with and without an external force (function dem_hook)")
ap.add_argument("--predict", default=None, help="DEM substeps per LB step (comma-separated): the 320-grain "
                "pack's cost from the measured per-LB-step costs (function predict)")
ap.add_argument("--settle", default=None,
                help="instead of the pack: taus (comma-separated) for the settling check of one sphere of "
                     "the mean equivalent diameter (free, the engine's own DEM) in a 4 d x 4 d laterally "
                     "periodic box 12 d tall, at --vpd (default 12) voxels per d; prints its settling speed")
a = ap.parse_args()


def settle(taus, vpd, d=0.2884e-3, rho_p=2650.0, rho_f=998.2, mu=1.002e-3, t_end=0.035, precision="float64"):
    """Settling speed of one free sphere at each tau (the drag's tau dependence, TRT)."""
    from lbdem.coupling.case import case_from_dict
    from lbdem.coupling.engine import terminal_velocity
    from lbdem.coupling.methods import simulation

    n = int(round(4 * vpd))
    dx = 4 * d / n
    H = 3 * n * dx
    out = []
    for tau in taus:
        case = case_from_dict({
            "domain": {"size": [n * dx, n * dx, H], "voxel_size": dx, "boundary": ["periodic", "periodic", "wall"]},
            "fluid": {"density": rho_f, "viscosity": mu, "tau": tau, "precision": precision},
            "gravity": [0.0, 0.0, -9.81], "numerics": {"lubrication": False},
            "particles": [{"shape": "sphere", "diameter": d, "density": rho_p,
                           "position": [0.5 * n * dx, 0.5 * n * dx, H - 1.5 * d], "motion": "free"}],
            "time": {"duration": t_end, "output_interval": 2.5e-4}}, source="settling check")
        c0 = time.process_time()
        sim = simulation(case, progress=False)
        res = sim.run()
        vz = res.velocity[:, 0, 2]
        t = res.time
        late = t >= t_end - 0.005
        u = float(-np.mean(vz[late]))
        out.append({"tau": float(sim.tau), "precision": precision, "dt_lb": float(sim.dt), "dem_substeps": int(sim.n_sub),
                    "u_settle_m_s": u, "u_last_ms_drift": float(-(vz[-1] - vz[late][0])),
                    "fall_d": float((res.position[0, 0, 2] - res.position[-1, 0, 2]) / d),
                    "mach_u": math.sqrt(3.0) * u * sim.dt / dx, "Re": rho_f * u * d / mu,
                    "lattice": [n, n, 3 * n], "cpu_s": time.process_time() - c0,
                    "u_terminal_SN_unbounded": terminal_velocity(d, rho_p, rho_f, mu, 9.81)})
        print(json.dumps(out[-1]), flush=True)
    return out


def predict(n_sub, dt_dem=1.7188e-6, dx=23.8e-6, groups=32, group_s=0.100, final_s=0.10, threads=2,
            mlups1=72.6, sweep_x2=1.8, bnd=(1.15, 0.151), bnd_x2=1.7, mapping=(5.1, 0.009), other=2.5,
            dem=(0.0, 0.0226), dem_x2=1.4, rebuild_s=12.0, n_col_nodes=156, bed_nodes=101, lateral=73 * 73):
    """Cost of the 320-grain fluid pack from the per-LB-step costs measured here (one thread, CPU ms;
    linear in the grains N: ``a + b N``) summed over the groups (N = 10 k).  2 threads divide the sweep
    by ``sweep_x2`` (idle 2-core coupled sweep: 89 against ~49 MLUPS, benchmarks/results/seed_cases.md),
    the link pass by ``bnd_x2`` (parallel over grains), the DEM by ``dem_x2`` (benchmarks/results/dem.md:
    300 sand grains 285 -> 203 s); mapping, hand-over and rebuilds stay serial.  Returns seconds by part."""
    dt_lb = n_sub * dt_dem
    f2 = threads > 1
    out = {"sweep": 0.0, "mapping": 0.0, "links": 0.0, "other": 0.0, "dem": 0.0, "rebuilds": groups * rebuild_s}
    spans = [(10 * k, group_s) for k in range(1, groups + 1)] + [(10 * groups, final_s)]
    for N, span in spans:
        n_lb = span / dt_lb
        nodes = lateral * (n_col_nodes + bed_nodes * N / (10.0 * groups))
        out["sweep"] += n_lb * nodes / (mlups1 * 1e6) / (sweep_x2 if f2 else 1.0)
        out["mapping"] += n_lb * 1e-3 * (mapping[0] + mapping[1] * N)
        out["links"] += n_lb * 1e-3 * (bnd[0] + bnd[1] * N) / (bnd_x2 if f2 else 1.0)
        out["other"] += n_lb * 1e-3 * other
        out["dem"] += n_lb * n_sub * 1e-3 * (dem[0] + dem[1] * N) / (dem_x2 if f2 else 1.0)
    out["total"] = sum(out.values())
    out["lb_steps"] = sum(span for _, span in spans) / dt_lb
    return out


def dem_hook(ckpt, steps=480):
    """CPU ms per DEM step of a checkpoint's bed (the grains at rest where they are) without an
    external force (the DEM's own chunks) and with a trivial one (one-step chunks, as the fluid
    scene runs), twice, interleaved: what the external-force path costs the DEM."""
    import h5py

    from lbdem.dem.scenes import _material, _shapes_in_use, build_container, merge_config
    from lbdem.dem.simulation import Simulation

    m = merge_config(cfg)
    with h5py.File(ckpt, "r") as h:
        pos, quat, sid = h["position"][()], h["quaternion"][()], h["shape_id"][()]
        n_all = int(h["frames/position"].shape[1])
    src = _shapes_in_use(read_source(a.lib, density=m["density"], count=n_all))
    cont, bed = build_container(m, src)
    Z = np.zeros((len(pos), 3))
    res = {"none": [], "hook": []}
    for _ in range(2):
        for mode in res:
            sim = Simulation(src.shapes, _material(m, src.density), cont, gravity=(0.0, 0.0, -m["gravity"]),
                             dt=m["dt"], bed_height=bed, progress=False, threads=1)
            sim.add(np.asarray(sid, np.int64), pos, quaternions=quat)
            sim.external = (lambda s_: (Z, Z)) if mode == "hook" else None
            sim.step(48)
            c = time.process_time()
            sim.step(steps)
            res[mode].append(1e3 * (time.process_time() - c) / steps)
    print(json.dumps({"ms_per_dem_step": res, "grains": len(pos), "load": os.getloadavg()}), flush=True)


if a.dem_hook:
    from lbdem.dem.sources import read_source

    dem_hook(a.dem_hook)
    sys.exit(0)

if a.predict:
    for ns in [int(v) for v in a.predict.split(",")]:
        for th in (1, 2):
            r = predict(ns, threads=th)
            print(json.dumps({"n_sub": ns, "threads": th, **{k: round(v) for k, v in r.items()}}))
    sys.exit(0)

if a.settle:
    settle([float(v) for v in a.settle.split(",")], a.vpd or 12.0, precision=a.precision)
    sys.exit(0)

cfg = yaml.safe_load(open(a.config))
cfg.setdefault("fluid", {})
if a.tau != "auto":
    cfg["fluid"]["tau"] = float(a.tau)
if a.vpd is not None:
    cfg["fluid"]["voxels_per_diameter"] = float(a.vpd)
cfg.setdefault("stop", {})["t_max"] = a.t_max
for kv in a.set:
    k, v = kv.split("=", 1)
    d = cfg
    ks = k.split(".")
    for kk in ks[:-1]:
        d = d.setdefault(kk, {})
    d[ks[-1]] = yaml.safe_load(v)

import numba  # noqa: E402

import lbdem.coupling.engine as _eng  # noqa: E402
import lbdem.dem.fluid_scene as _fs  # noqa: E402
import lbdem.dem.simulation as _sim  # noqa: E402
from lbdem.dem import insertion as _ins  # noqa: E402
from lbdem.dem.scenes import run_scene  # noqa: E402
from lbdem.dem.sources import read_source  # noqa: E402

# the engine's and the scene's phase clocks count CPU time (the machine is shared)
_cpu = types.SimpleNamespace(perf_counter=time.process_time)
_eng._time = _cpu
_fs._time = _cpu

acc = {"hook_all": 0.0, "lb_step": 0.0, "rebuild": 0.0, "hook_calls": 0, "vmax": 0.0}
groups = []


def _wrap(cls, name, key):
    orig = getattr(cls, name)

    def f(self, *args, **kw):
        t0 = time.process_time()
        try:
            return orig(self, *args, **kw)
        finally:
            acc[key] += time.process_time() - t0
    setattr(cls, name, f)


_wrap(_fs.LatticeFluid, "__call__", "hook_all")
_wrap(_fs.LatticeFluid, "_rebuild", "rebuild")
_orig_lb = _fs.LatticeFluid._lb_step


def _lb_step(self, sim):
    v = np.asarray(sim.velocities)
    if len(v):
        acc["vmax"] = max(acc["vmax"], float(np.max(np.linalg.norm(v, axis=1))))
    t0 = time.process_time()
    try:
        return _orig_lb(self, sim)
    finally:
        acc["lb_step"] += time.process_time() - t0


_fs.LatticeFluid._lb_step = _lb_step
_orig_call = _fs.LatticeFluid.__call__


def _count_calls(self, sim):
    acc["hook_calls"] += 1
    return _orig_call(self, sim)


_fs.LatticeFluid.__call__ = _count_calls
_orig_ng = _ins.Inserter.next_group


def _next_group(self, t, *args):
    groups.append(float(t))
    return _orig_ng(self, t, *args)


_ins.Inserter.next_group = _next_group
_orig_ext = _sim.Simulation._external


def _external(self):
    t0 = time.process_time()
    try:
        return _orig_ext(self)
    finally:
        acc.setdefault("sim_external", 0.0)
        acc["sim_external"] += time.process_time() - t0


_sim.Simulation._external = _external



def late_state(ckpt, n_lb, lift):
    """The fluid coupled to a bed from a (vacuum) packing checkpoint: its grains at rest, the
    last group lifted by ``lift`` m and released there (a group falling onto the bed); ``n_lb``
    LB steps.  Returns what run_scene's settings hold for the time split."""
    import h5py

    from lbdem.dem.scenes import _material, _shapes_in_use, build_container, merge_config

    with h5py.File(ckpt, "r") as h:
        pos = h["position"][()]
        quat = h["quaternion"][()]
        sid = h["shape_id"][()]
        n_all = int(h["frames/position"].shape[1])
    m = merge_config(cfg)
    src = _shapes_in_use(read_source(a.lib, density=m["density"], count=n_all))
    container, bed = build_container(m, src)
    fl = _fs.LatticeFluid(src, m, container)
    fl._holder["sids"] = np.asarray(sid, np.int64)
    sim = _sim.Simulation(src.shapes, _material(m, src.density), container, gravity=(0.0, 0.0, -m["gravity"]),
                          dt=m["dt"], bed_height=bed, progress=False,
                          threads=None if m["threads"] == "auto" else m["threads"])
    sim.threads = int(numba.config.NUMBA_NUM_THREADS)  # threads: auto on a level-set bed (run_scene)
    pos = np.array(pos)
    pos[-10:, 2] += lift
    sim.add(np.asarray(sid, np.int64), pos, quaternions=quat)
    sim.external = fl
    # warm-up (the first LB step builds the engine; numba caches load): 3 LB steps, then the
    # clocks start again
    fl._fix_time_step(float(sim.dt))
    sim.step(3 * fl.n_sub)
    rebuild_s = acc["rebuild"]
    for k in list(acc):
        acc[k] = 0.0 if k != "hook_calls" else 0
    acc["rebuild_s_first"] = rebuild_s
    for ph_ in (fl.engine.phase_times, fl.t_fluid_phases):
        for k in ph_:
            ph_[k] = 0.0
    fl.t_coupling = 0.0
    fl.lb_steps = fl.node_steps = fl.held_steps = 0
    s0 = int(sim.stats["steps"])
    global c0, w0
    c0 = time.process_time()
    w0 = time.perf_counter()
    sim.step(n_lb * fl.n_sub)
    fl.finish(sim)
    return sim, {"fluid": fl.info["fluid"], "dt": float(sim.dt), "groups": 0, "stop_reason": "late state",
                 "final_max_overlap_over_d": float(sim.max_overlap()) / float(src.mean_diameter()),
                 "steps": int(sim.stats["steps"]) - s0}


def map_pass(sim, reps=3, calls=40):
    """Wall ms per mapping of the late state's engine with every grain moved (all visited), the
    parallel centre-inside pass off (serial tests) and on, interleaved; medians over ``calls``
    calls (the first 5 left out) per repetition, and the pass's own share."""
    import lbdem.coupling.engine as E
    import lbdem.coupling.mapping as mp

    eng = sim.external.engine
    orig, t_pass = mp.inside_pass, []

    def timed(*args):
        t0 = time.perf_counter()
        orig(*args)
        t_pass.append(time.perf_counter() - t0)

    mp.inside_pass = timed
    out = {"P": int(eng.P), "level_sets": int(np.count_nonzero(eng.kind == mp.LEVELSET)), "nodes": int(eng.N),
           "load": [round(v, 2) for v in os.getloadavg()]}
    top = int(numba.config.NUMBA_NUM_THREADS)
    pm0 = E.PARALLEL_MAP
    for nt in sorted({1, top}):
        numba.set_num_threads(nt)
        for _rep in range(reps):
            for lab, pm in (("serial", 10 ** 9), ("pass", pm0)):
                E.PARALLEL_MAP = pm
                ts = []
                t_pass.clear()
                for k in range(calls):
                    eng.X[:, 0] += (0.02 if k % 2 == 0 else -0.02) * eng.dx
                    t0 = time.perf_counter()
                    eng._map()
                    ts.append(time.perf_counter() - t0)
                out.setdefault(f"{lab}_ms_{nt}t", []).append(round(1e3 * float(np.median(ts[5:])), 3))
                if t_pass:
                    out.setdefault(f"pass_own_ms_{nt}t", []).append(round(1e3 * float(np.median(t_pass[5:])), 3))
    E.PARALLEL_MAP = pm0
    mp.inside_pass = orig
    for nt in sorted({1, top}):
        s_, p_ = np.median(out[f"serial_ms_{nt}t"]), np.median(out.get(f"pass_ms_{nt}t", [np.nan]))
        out[f"speedup_{nt}t"] = round(float(s_ / p_), 3)
    return out


load0 = os.getloadavg()
c0 = time.process_time()
w0 = time.perf_counter()
if a.late and a.map_pass:
    pk, _ = late_state(a.late, 1, a.late_lift)
    print(json.dumps({"map_pass": map_pass(pk), "threads": int(numba.config.NUMBA_NUM_THREADS)}), flush=True)
    sys.exit(0)
if a.late:
    pk, st = late_state(a.late, a.late_steps, a.late_lift)
else:
    src = read_source(a.lib, density=cfg.get("density", 2650.0), count=a.count)
    pk = run_scene(src, "fluid", cfg, seed=a.seed, progress=False)
    st = pk.settings
cpu = time.process_time() - c0
wall = time.perf_counter() - w0
fi = st["fluid"]
ph = fi["time_fluid_phases_s"]
nlb = max(int(fi["lb_steps"]), 1)
sweep = ph.get("lb_sweep", 0.0)
coup_eng = sum(ph.get(k, 0.0) for k in ("mapping", "refill", "boundary", "diagnostics"))
eng_dem = ph.get("dem", 0.0)  # the engine's own _move (prescribed grains; no DEM of its own)
# the hand-over per LB step: _lb_step minus the engine's phases spent inside it
handover = acc["lb_step"] - sweep - coup_eng - eng_dem
hook_other = acc["hook_all"] - acc["lb_step"] - acc["rebuild"]  # hook on every DEM step, LB step excluded
dem = cpu - acc["hook_all"]  # DEM (the run's CPU outside the hook)
dem_ext_other = acc.get("sim_external", 0.0) - acc["hook_all"]  # Simulation._external's own checks
n_sub = int(fi["dem_substeps"])
dt_lb = float(fi["dt_lb"])
dx = float(fi["voxel_size"])
node_steps = int(fi["node_steps"])
ig = np.diff(groups) if len(groups) > 1 else np.array([])
res = {
    "count": a.count, "seed": a.seed, "tau": float(fi["tau"]), "tau_arg": a.tau,
    "voxels_per_mean_d": float(fi["voxels_per_diameter"]), "voxel_m": dx,
    "voxels_per_smallest_d": float(fi["voxels_per_smallest_diameter"]),
    "lattice_max": fi["lattice_max"], "nodes_max": int(fi["lattice_nodes_max"]),
    "dt_dem": float(st["dt"]), "n_sub": n_sub, "dt_lb": dt_lb, "lb_steps": nlb, "dem_steps": int(st["steps"]),
    "late": a.late, "t_end": float(pk.time), "groups": int(st["groups"]), "group_times": groups,
    "group_intervals_s": ig.round(4).tolist(), "stop": st["stop_reason"],
    "threads": int(numba.config.NUMBA_NUM_THREADS), "cpu_s": cpu, "wall_s": wall,
    "load": [round(v, 2) for v in load0], "load_end": [round(v, 2) for v in os.getloadavg()],
    "ms_per_lb": {
        "sweep": 1e3 * sweep / nlb, "coupling_engine": 1e3 * coup_eng / nlb,
        "mapping": 1e3 * ph.get("mapping", 0.0) / nlb, "refill": 1e3 * ph.get("refill", 0.0) / nlb,
        "boundary": 1e3 * ph.get("boundary", 0.0) / nlb, "diagnostics": 1e3 * ph.get("diagnostics", 0.0) / nlb,
        "engine_move": 1e3 * eng_dem / nlb, "handover": 1e3 * handover / nlb,
        "rebuild": 1e3 * acc["rebuild"] / nlb, "hook_between": 1e3 * hook_other / nlb,
        "dem": 1e3 * dem / nlb, "total": 1e3 * cpu / nlb},
    "rebuild_s_first": acc.get("rebuild_s_first"),
    "hook_us_per_dem_step": 1e6 * (hook_other + dem_ext_other) / max(acc["hook_calls"], 1),
    "dem_ms_per_dem_step": 1e3 * dem / max(int(st["steps"]), 1),
    "mlups_cpu": node_steps / sweep / 1e6 if sweep > 0 else 0.0,
    "mean_nodes": node_steps / nlb,
    "grain_vmax_m_s": acc["vmax"], "mach_at_vmax": math.sqrt(3.0) * acc["vmax"] * dt_lb / dx,
    "fluid_mach_max": float(fi["mach_max"]), "held_fraction": fi["held_grain_steps"] / max(nlb * 1.0, 1.0),
    "expected_speed_m_s": float(fi["expected_speed_m_s"]),
    "final_max_overlap_over_d": float(st["final_max_overlap_over_d"]),
}
print(json.dumps(res), flush=True)
if a.md:
    m = res["ms_per_lb"]
    row = (f"| {res['threads']} | {a.tau} -> {res['tau']:.3f} | {res['voxels_per_mean_d']:.2f} | {n_sub} | "
           f"{res['lattice_max'][0]}x{res['lattice_max'][1]}x{res['lattice_max'][2]} | {res['mean_nodes'] / 1e6:.3f} | "
           f"{nlb} | {res['t_end']:.3f} | {m['sweep']:.2f} | {m['coupling_engine']:.2f} "
           f"({m['mapping']:.2f}/{m['refill']:.2f}/{m['boundary']:.2f}) | {m['engine_move']:.2f} | "
           f"{m['handover'] + m['rebuild']:.2f} | {m['hook_between']:.2f} ({res['hook_us_per_dem_step']:.0f} us) | "
           f"{m['dem']:.2f} | {m['total']:.2f} | {res['mlups_cpu']:.1f} | {res['mach_at_vmax']:.3f} "
           f"({res['grain_vmax_m_s'] * 1e3:.0f} mm/s) | {res['load'][0]:.1f} |\n")
    with open(a.md, "a") as fh:
        fh.write(row)
sys.exit(0)

"""Packing checkpoints: the state of a running scene (``lbdem pack``), saved and resumed.

``run_scene(..., checkpoint=PATH, checkpoint_every=S, resume=True)`` (``lbdem pack
--checkpoint-every S --resume``, PATH = ``OUT.ckpt.h5``) writes, atomically and at the
top of the scene loop every S seconds of wall time, what the rest of the run depends on:

==================  =====================================================================
bodies              shape ids, positions (m), quaternions, velocities (m/s), angular
                    velocities (rad/s), simulated time (s), engine step counters
inserter            next grain index, time and members of the last group, group count
random generator    the scene's numpy Generator state (insertion positions, orientations)
loop                steps so far, next frame time, start of the current rest window,
                    separation records, threads in use
frames              the trajectory frames recorded so far
forces              the scene's external forces where they hold a state: the fluid scene's
                    lattice (populations, the coupled engine's particle state and force
                    history, the DEM substep counter; ``LatticeFluid.save_state``)
sleep               the sleeping grains and their slow timers (:mod:`lbdem.dem.sleep`)
fingerprint         SHA-1 of the source, the scene and every setting (a checkpoint of
                    another run is refused with one line)
==================  =====================================================================

Not kept: the contacts' tangential springs and the pair list (rebuilt on the first step
after a resume, as the coupled runs' restart does).  A resumed packing therefore follows
a slightly different trajectory from the uninterrupted one; its porosity agrees within
the 0.02 the DEM validation uses (benchmarks/results/dem.md), which
``tests/test_reliability.py`` checks.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from pathlib import Path

import numpy as np

from ..errors import InputError, ParameterError

FORMAT = "lbdem-pack-checkpoint-1"
_FRAME_KEYS = ("time", "count", "position", "quaternion", "velocity", "omega")


def checkpoint_path(out):
    """``OUT.ckpt.h5`` beside the packing file ``OUT``."""
    return Path(str(out) + ".ckpt.h5")


#: settings that do not change the trajectory so far: a resumed run may change them
#: (e.g. a longer ``t_max`` extends a run that hit its time limit)
_FREE = {"t_max", "threads"}


def _strip(d):
    if isinstance(d, dict):
        return {k: _strip(v) for k, v in d.items() if k not in _FREE}
    return d


def fingerprint(source, scene, cfg):
    """SHA-1 (hex) of the source (description, counts, shapes), the scene and the settings
    (all but ``t_max`` and ``threads``)."""
    from ..io import json_text

    h = hashlib.sha1()
    h.update(json_text({"scene": scene, "cfg": _strip(cfg), "source": getattr(source, "description", ""),
                        "counts": np.asarray(getattr(source, "counts", [])).tolist(),
                        "n_shapes": len(getattr(source, "shapes", []))}, default=str).encode())
    return h.hexdigest()


class SceneCheckpoint:
    """Saves a scene's state every ``every`` seconds (:meth:`maybe_save`); see the module docstring."""

    def __init__(self, path, every, fp, forces=None, sleep=None):
        self.path, self.every, self.fp, self.forces, self.sleep = Path(path), float(every), fp, forces, sleep
        self.t_last = time.perf_counter()

    def maybe_save(self, sim, ins, rng, frames, loop):
        """Save now if ``every`` seconds have passed since the last save (or the start)."""
        if time.perf_counter() - self.t_last >= self.every:
            self.save_now(sim, ins, rng, frames, loop)

    def save_now(self, sim, ins, rng, frames, loop):
        """Save the state now (also on the way out of an interrupted run)."""
        save(self.path, self.fp, sim, ins, rng, frames, loop, forces=self.forces, sleep=self.sleep)
        self.t_last = time.perf_counter()

    def finish(self):
        """Remove the checkpoint (call once the packing is written: ``lbdem pack`` does)."""
        self.path.unlink(missing_ok=True)


def start(checkpoint, every, resume, source, scene, cfg, sim, ins, rng, frames, loop, forces=None, sleep=None):
    """Set up checkpoints for a scene run; restore the state when resuming.

    ``forces`` (the scene's external forces) is saved and restored with the bodies when
    it has ``save_state(h5group)`` / ``load_state(h5group, sim)`` (the LBM fluid of the
    fluid scene: its lattice); a stateless one (gravity only, plug flow) needs neither.
    ``sleep`` (the scene's :class:`lbdem.dem.sleep.Sleeper`) likewise, when enabled.

    Returns
    -------
    (SceneCheckpoint or None, loop)
        ``loop`` = (next_frame, rest_since, steps, n_sep): the given values, or the
        checkpoint's when it was resumed.
    """
    if checkpoint is None:
        if every is not None or resume:
            raise ParameterError("checkpoint_every / resume need a checkpoint path (lbdem pack: --out)")
        return None, loop
    if every is not None and not (float(every) > 0):
        raise ParameterError(f"checkpoint_every={every} s must be > 0")
    ck = SceneCheckpoint(checkpoint, 600.0 if every is None else every, fingerprint(source, scene, cfg), forces,
                         sleep)
    if resume and ck.path.exists():
        loop = restore(ck.path, ck.fp, sim, ins, rng, frames, forces=forces, sleep=sleep)
    return ck, loop


def save(path, fp, sim, ins, rng, frames, loop, forces=None, sleep=None):
    """Write the scene state atomically (see the module docstring)."""
    import h5py

    from ..io import atomic_path, json_text

    next_frame, rest_since, steps, n_sep = loop
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        f.attrs["format"] = FORMAT
        f.attrs["fingerprint"] = fp
        f.attrs["state"] = json_text({
            "time": float(sim.time), "steps": int(steps), "next_frame": float(next_frame),
            "rest_since": rest_since, "n_sep": list(n_sep), "threads": sim.threads,
            "stats": dict(getattr(sim, "stats", {}) or {}),
            "ins": {"next_index": int(ins.next_index), "last_time": float(ins.last_time)
                    if math.isfinite(ins.last_time) else None, "n_groups": int(ins.n_groups)},
            "rng": rng.bit_generator.state}, default=str)
        for k, attr in (("shape_id", "shape_ids"), ("position", "positions"), ("quaternion", "quaternions"),
                        ("velocity", "velocities"), ("omega", "omegas")):
            f.create_dataset(k, data=np.asarray(getattr(sim, attr)))
        f.create_dataset("last_group", data=np.asarray(ins.last_group, np.int64))
        g = f.create_group("frames")
        for k in _FRAME_KEYS:
            if frames.get(k):
                g.create_dataset(k, data=np.asarray(frames[k]))
        if hasattr(forces, "save_state"):
            forces.save_state(f.create_group("forces"))
        if getattr(sleep, "enabled", False):
            sleep.save_state(f.create_group("sleep"), sim)
    return Path(path)


def restore(path, fp, sim, ins, rng, frames, forces=None, sleep=None):
    """Put the checkpoint's state into ``sim``, ``ins``, ``rng`` and ``frames``; return the loop values."""
    import h5py

    from ..io import reading

    p = Path(path)
    with reading(p, "packing checkpoint"), h5py.File(p, "r") as f:
        if f.attrs.get("format") != FORMAT:
            raise InputError(f"{p}: not an lbdem packing checkpoint; delete it or run without --resume")
        if f.attrs.get("fingerprint") != fp:
            raise InputError(f"{p}: this checkpoint was written for another source, scene or settings; "
                             "delete it or run without --resume")
        st = json.loads(f.attrs["state"])
        arrays = {k: f[k][()] for k in ("shape_id", "position", "quaternion", "velocity", "omega",
                                        "last_group")}
        fr = {k: f["frames"][k][()] for k in f["frames"]}
        if len(arrays["shape_id"]):
            sim.add(arrays["shape_id"], arrays["position"], quaternions=arrays["quaternion"],
                    velocities=arrays["velocity"], omegas=arrays["omega"])
        sim.time = float(st["time"])
        if hasattr(forces, "load_state"):
            if "forces" not in f:
                raise InputError(f"{p}: this checkpoint holds no state of the scene's fluid; delete it or "
                                 "run without --resume")
            forces.load_state(f["forces"], sim)
        if getattr(sleep, "enabled", False) and "sleep" in f:
            sleep.load_state(f["sleep"], sim)
    if st.get("threads") is not None:
        sim.threads = st["threads"]
    if isinstance(getattr(sim, "stats", None), dict):
        sim.stats.update(st.get("stats") or {})
    ins.next_index = int(st["ins"]["next_index"])
    ins.last_time = -np.inf if st["ins"]["last_time"] is None else float(st["ins"]["last_time"])
    ins.n_groups = int(st["ins"]["n_groups"])
    ins.last_group = arrays["last_group"]
    rng.bit_generator.state = st["rng"]
    for k in _FRAME_KEYS:
        frames[k] = list(fr[k]) if k in fr else []
    return float(st["next_frame"]), st["rest_since"], int(st["steps"]), list(st["n_sep"])

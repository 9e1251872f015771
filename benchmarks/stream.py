"""STREAM-like memory bandwidth of this machine (copy and triad, numba prange).

Usage::

    NUMBA_NUM_THREADS=2 python benchmarks/stream.py [--mbytes 400] [--reps 7] [--threads 2]

Four loops over float64 arrays, bytes counted by the STREAM convention (each element
read once and written once; the write-allocate read of a destination line is NOT
counted, the figure that includes it is reported alongside as ``*_wa``):

* ``copy``   ``b[i] = a[i] + s`` (s = 0 at run time, so LLVM cannot turn the loop into
  ``memcpy``): ordinary stores, 16 B/element counted (+8 B write-allocate).  This is
  the pattern of a two-array (A-B) LBM kernel and the primary roofline.
* ``memcpy`` ``b[i] = a[i]``: LLVM recognises the idiom and calls ``memcpy``, which
  uses non-temporal stores on large arrays (no write-allocate), 16 B/element.
* ``update`` ``a[i] = s * a[i]``: in place, 16 B/element, no write-allocate; the
  ceiling of an in-place (AA / esoteric-twist) LBM kernel.
* ``triad``  ``a[i] = b[i] + s * c[i]``: 24 B/element counted (+8 B write-allocate).

Arrays are much larger than the last level cache (default 400 MB each); each figure
is the median of ``--reps`` timed repetitions after one warm-up.

``measure_bandwidth()`` is imported by ``lbm_throughput.py`` so that the roofline is
measured in the same run as the LBM kernels.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numba
import numpy as np
from numba import njit, prange


@njit(parallel=True, cache=True)
def _copy(a, b, s):
    for i in prange(a.size):
        b[i] = a[i] + s


@njit(parallel=True, cache=True)
def _memcpy(a, b):
    for i in prange(a.size):
        b[i] = a[i]


@njit(parallel=True, cache=True)
def _update(a, s):
    for i in prange(a.size):
        a[i] = s * a[i]


@njit(parallel=True, cache=True)
def _triad(a, b, c, s):
    for i in prange(a.size):
        a[i] = b[i] + s * c[i]


@njit(parallel=True, cache=True)
def _fill(a, v):
    for i in prange(a.size):
        a[i] = v


def _median_time(fn, args, reps):
    fn(*args)  # warm-up (and compilation on a cold cache)
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn(*args)
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), ts


def measure_bandwidth(mbytes=400.0, reps=7, threads=None, triad=True):
    """Measure memory bandwidth with numba ``prange`` loops (STREAM-like).

    Parameters
    ----------
    mbytes : float
        Size of each array in MB (1e6 bytes); keep it far above the cache size.
    reps : int
        Timed repetitions; the median is reported.
    threads : int, optional
        numba thread count (default: the current ``numba.get_num_threads()``).
    triad : bool
        Also run the triad (needs a third array).

    Returns
    -------
    dict
        Bytes per second, read + write, write-allocate not counted: ``copy_Bps``
        (ordinary stores, the primary roofline), ``memcpy_Bps`` (non-temporal
        stores), ``update_Bps`` (in place), ``triad_Bps``; with write-allocate
        counted: ``copy_wa_Bps``, ``triad_wa_Bps``; ``best_Bps`` (largest of the
        non-write-allocate figures), ``copy_all_Bps`` (every repetition),
        ``array_bytes``, ``threads``, ``reps``.
    """
    if threads is not None:
        numba.set_num_threads(int(threads))
    nthreads = numba.get_num_threads()
    n = int(mbytes * 1e6 // 8)
    a = np.empty(n)
    b = np.empty(n)
    # first touch in parallel so pages are spread like the kernels will use them
    _fill(a, 1.0)
    _fill(b, 2.0)
    out = {"array_bytes": n * 8, "threads": nthreads, "reps": reps}
    med, ts = _median_time(_copy, (a, b, 0.0), reps)
    out["copy_Bps"] = 16.0 * n / med
    out["copy_wa_Bps"] = 24.0 * n / med
    out["copy_all_Bps"] = [16.0 * n / t for t in ts]
    med, _ = _median_time(_memcpy, (a, b), reps)
    out["memcpy_Bps"] = 16.0 * n / med
    med, _ = _median_time(_update, (a, 1.0), reps)
    out["update_Bps"] = 16.0 * n / med
    if triad:
        c = np.empty(n)
        _fill(c, 0.5)
        med, _ = _median_time(_triad, (a, b, c, 3.0), reps)
        out["triad_Bps"] = 24.0 * n / med
        out["triad_wa_Bps"] = 32.0 * n / med
        del c
    out["best_Bps"] = max(out[k] for k in ("copy_Bps", "memcpy_Bps", "update_Bps", "triad_Bps") if k in out)
    return out


def format_bandwidth(r):
    """One line per loop, GB/s (1e9 B/s)."""
    lines = [f"STREAM-like, numba prange, {r['threads']} threads, arrays {r['array_bytes'] / 1e6:.0f} MB, "
             f"median of {r['reps']} (bytes: read + write, write-allocate not counted)"]
    lines.append(f"copy   (ordinary stores): {r['copy_Bps'] / 1e9:7.2f} GB/s  "
                 f"({r['copy_wa_Bps'] / 1e9:.2f} GB/s with write-allocate)")
    lines.append(f"memcpy (non-temporal)   : {r['memcpy_Bps'] / 1e9:7.2f} GB/s")
    lines.append(f"update (in place)       : {r['update_Bps'] / 1e9:7.2f} GB/s")
    if "triad_Bps" in r:
        lines.append(f"triad                   : {r['triad_Bps'] / 1e9:7.2f} GB/s  "
                     f"({r['triad_wa_Bps'] / 1e9:.2f} GB/s with write-allocate)")
    lines.append("copy reps (GB/s): " + " ".join(f"{x / 1e9:.2f}" for x in r["copy_all_Bps"]))
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mbytes", type=float, default=400.0, help="size of each array, MB (1e6 B)")
    p.add_argument("--reps", type=int, default=7, help="timed repetitions (median reported)")
    p.add_argument("--threads", type=int, default=int(os.environ.get("NUMBA_NUM_THREADS", "2")),
                   help="numba threads")
    args = p.parse_args(argv)
    r = measure_bandwidth(args.mbytes, args.reps, args.threads)
    print(format_bandwidth(r))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Named records passed to the DEM kernels (numba).

The kernels of :mod:`lbdem.dem.contact`, :mod:`lbdem.dem.integrate` and
:mod:`lbdem.dem.broadphase` take their arrays grouped in these named tuples and
read them by field name (``shapes.node_off``, ``bodies.pos``), so that an argument
or field order slip is a compile error instead of a silent wrong result.  numba
types a named tuple by its field types and resolves attribute access at compile
time: reading a field costs nothing at run time; passing a record from Python
costs a few microseconds per call (a kernel call advances up to a whole stability
check interval, see :class:`lbdem.dem.simulation.Simulation`).  Measured against
the earlier positional tuples in ``benchmarks/results/dem.md`` ("Named kernel
records").

Records (all arrays C-contiguous, SI units; N bodies, S shapes, P candidate pairs,
W walls):

- :class:`ShapeTable` - the shapes, flattened by
  :func:`lbdem.dem.bodies.pack_shapes`.
- :class:`Bodies` - the state of the bodies and the external loads of a step.
- :class:`Pairs` - the candidate pair list (CSR by the first body) and its
  per-pair contact state.
- :class:`Walls` - the container walls and the per body-wall contact state.
- :class:`Frame` - the periodic frame (minimum image).
- :class:`Params` - the contact law and integration parameters (scalars).

and the results of the per-contact kernels (scalars, returned by value):
:class:`Contact` (narrow phase), :class:`NodeSums` (penetrating nodes),
:class:`ContactForce` (contact law), :class:`WallLoad` (wall forces on a body).

Not a kernel record: :class:`DictView`, the read-only dict access that shapes and
containers give to code written against the dict forms ``packing.h5`` stores.
"""

from __future__ import annotations

from collections import namedtuple

__all__ = ["Bodies", "Contact", "ContactForce", "Frame", "NodeSums", "Pairs", "Params", "ShapeTable", "WallLoad",
           "Walls", "LAW_HERTZ", "LAW_LINEAR"]

LAW_LINEAR, LAW_HERTZ = 0, 1

ShapeTable = namedtuple("ShapeTable", [
    "stype",     # int32 (S,): 0 sphere, 1 cylinder, 2 level set
    "srad",      # (S,) contact radius, m (effective radius of the contact law)
    "sbound",    # (S,) bounding radius about the centroid, m
    "ssize",     # (S,) characteristic size (largest extent), m
    "svol",      # (S,) volume, m^3
    "smom",      # (S, 3) principal moments per unit density, m^5
    "scyl",      # (S, 2) cylinder radius and half length, m
    "node_off",  # int64 (S + 1,) surface node range of each shape, into ``nodes``
    "nodes",     # (M, 3) body-frame surface nodes, m (stored cluster by cluster)
    "sdf_off",   # int64 (S,) start of each level set's grid in ``sdf_data``
    "sdf_dims",  # int64 (S, 3) grid size (nx, ny, nz)
    "sdf_org",   # (S, 3) body-frame grid origin (x, y, z), m
    "sdf_h",     # (S, 3) grid spacing (hx, hy, hz), m
    "sdf_data",  # float32 (K,) signed distances of all grids, [z, y, x] order each, m
    "sbox",      # (S, 3) body-frame half extents of the surface, m
    "clu_off",   # int64 (S + 1,) node cluster range of each shape
    "clu_node",  # int64 (C + 1,) node range of each cluster, into ``nodes``
    "clu_c",     # (C, 3) body-frame cluster centres, m
    "clu_r",     # (C,) cluster bounding radii, m
    "slip",      # (S,) Lipschitz bound of each shape's signed distance
    "nbox",      # (S, 2, 3) body-frame box [lo, hi] of the nodes, m
    "sol",       # (S, 2, 3) body-frame box of the solid (outside it phi >= 0), m
    "sup_off",   # int64 (S + 1,) super-cluster range of each shape
    "sup_clu",   # int64 (G + 1,) cluster range of each super-cluster
    "sup_c",     # (G, 3) super-cluster centres, m
    "sup_r",     # (G,) super-cluster bounding radii, m
])
ShapeTable.__doc__ = """Shape table read by the kernels (see :func:`lbdem.dem.bodies.pack_shapes`).

Fields: ``stype`` (int32 (S,): 0 sphere, 1 cylinder, 2 level set), ``srad`` (contact
radius), ``sbound`` (bounding radius), ``ssize`` (size), ``svol`` (volume), ``smom``
((S, 3) principal moments per unit density), ``scyl`` ((S, 2) cylinder radius, half
length), ``node_off`` (int64 (S+1,) node range per shape), ``nodes`` ((M, 3) body-frame
surface nodes), ``sdf_off``, ``sdf_dims`` ((nx, ny, nz)), ``sdf_org`` ((x, y, z)),
``sdf_h`` ((hx, hy, hz)), ``sdf_data`` (float32 grids), ``sbox`` ((S, 3) half extents),
``clu_off``, ``clu_node``, ``clu_c``, ``clu_r`` (node clusters), ``slip`` (Lipschitz
bounds), ``nbox``, ``sol`` ((S, 2, 3) node and solid boxes), ``sup_off``, ``sup_clu``,
``sup_c``, ``sup_r`` (super-clusters).  SI units.
"""

Bodies = namedtuple("Bodies", [
    "pos",        # (N, 3) centroids, m
    "vel",        # (N, 3) velocities, m/s
    "ang_mom_b",  # (N, 3) angular momentum in the body (principal) frame, kg m^2/s
    "quat",       # (N, 4) orientations (w, x, y, z), body to lab
    "omega",      # (N, 3) angular velocities, lab frame, rad/s
    "force",      # (N, 3) total force of the last evaluation, N
    "torque",     # (N, 3) total torque of the last evaluation (lab), N m
    "mass",       # (N,) kg
    "inertia",    # (N, 3) principal moments, kg m^2
    "iso",        # bool (N,): isotropic inertia (rotated in one go)
    "sid",        # int64 (N,) shape index
    "pos_ref",    # (N, 3) centroids at the last pair-list build, m
    "node_evals",  # int64 (N,) contact-node evaluations (statistics)
    "f_ext",      # (N, 3) external force of the step, N
    "t_ext",      # (N, 3) external torque of the step, N m
    "asleep",     # bool (N,): held fixed (not moved, no forces summed; lbdem.dem.sleep)
])
Bodies.__doc__ = """Body state and the external loads of a step.

Fields: ``pos``, ``vel``, ``ang_mom_b`` (body frame), ``quat`` ((w, x, y, z) body to
lab), ``omega`` (lab), ``force``, ``torque`` (last evaluation), ``mass``, ``inertia``
(principal), ``iso`` (isotropic inertia), ``sid`` (shape index), ``pos_ref``
(positions at the last pair-list build), ``node_evals`` (statistics), ``f_ext``,
``t_ext`` (external loads, constant over the step), ``asleep`` (bodies held fixed:
:mod:`lbdem.dem.sleep`).  SI units.
"""

Pairs = namedtuple("Pairs", [
    "start",     # int64 (N + 1,) row pointers: pairs of body i are start[i]:start[i+1]
    "pj",        # int64 (P,) second body j > i of each pair, sorted within a row
    "tstart",    # int64 (N + 1,) pairs by their second body: tpair[tstart[j]:tstart[j+1]]
    "tpair",     # int64 (P,) pair indices ordered by second body
    "hist",      # (P, HIST) contact history (tangential spring, rolling, last overlap, twist)
    "flag",      # int8 (P,) 0 no contact yet, 1 impact, 2 initial overlap
    "force",     # (P, 3) force on i, N
    "torque_i",  # (P, 3) torque on i, N m
    "torque_j",  # (P, 3) torque on j, N m
    "overlap",   # (P,) overlap, m (0: no contact)
    "energy",    # (P,) elastic energy, J
    "nc_off",    # int64 (2P + 1,) node-list range of each pair direction (slot 2 p + d), into nc_idx
    "nc_n",      # int32 (2P,) listed nodes of a slot; -1 no list yet, -2 list overflowed
    "nc_ref",    # (2P, 13) relative pose the list was made at (M row-major, t, m) and its skin, m
    "nc_idx",    # int32 (nc_off[-1],) listed node indices (lbdem.dem.contact.nodes_into)
])
Pairs.__doc__ = """Candidate pair list (CSR by the first body, i < j) and per-pair contact state.

Fields: ``start``, ``pj`` (CSR rows), ``tstart``, ``tpair`` (the same pairs by their
second body), ``hist`` ((P, HIST) history), ``flag`` (0 none, 1 impact, 2 initial
overlap), ``force`` (on i), ``torque_i``, ``torque_j``, ``overlap`` (m), ``energy`` (J);
``nc_off``, ``nc_n``, ``nc_ref``, ``nc_idx``: the node lists of the narrow phase
(:func:`lbdem.dem.contact.nodes_into`; work saved only, never a different result).
"""

Walls = namedtuple("Walls", [
    "kind",     # int32 (W,) 0 plane, 1 inside of a vertical cylinder
    "point",    # (W, 3) a point of the plane / the cylinder axis, m
    "normal",   # (W, 3) plane normal into the container
    "radius",   # (W,) cylinder radius, m
    "n_walls",  # int: number of walls W (the arrays hold at least one row)
    "hist",     # (N * W, HIST) body-wall contact history, row = body * W + wall
    "flag",     # int8 (N * W,)
    "overlap",  # (N * W,) m
    "energy",   # (N * W,) J
])
Walls.__doc__ = """Container walls (see :meth:`lbdem.dem.walls.Container.arrays`) and the
body-wall contact state (row ``body * n_walls + wall``).

Fields: ``kind`` (0 plane, 1 cylinder side), ``point``, ``normal``, ``radius``,
``n_walls``, ``hist``, ``flag``, ``overlap`` (m), ``energy`` (J).
"""

Frame = namedtuple("Frame", [
    "lo",        # (3,) lower corner of the periodic frame, m
    "length",    # (3,) frame lengths, m (1 on open axes)
    "periodic",  # int32 (3,) periodic axes
])
Frame.__doc__ = "Periodic frame: ``lo`` (m), ``length`` (m), ``periodic`` (int32 flags)."

Params = namedtuple("Params", [
    "dt",        # time step, s
    "gx", "gy", "gz",  # gravity, m/s^2
    "law",       # LAW_LINEAR or LAW_HERTZ
    "kn",        # linear normal stiffness, N/m
    "kt_ratio",  # linear tangential / normal stiffness
    "e_star",    # Hertz effective Young's modulus E*, Pa
    "g_star",    # Mindlin effective shear modulus G*, Pa
    "damping",   # dashpot coefficient a (F_d = -a sqrt(m* S) v)
    "mu",        # body-body friction
    "mu_wall",   # body-wall friction
    "mu_roll",   # rolling friction
    "cap",       # initial-overlap threshold, fraction of the smaller body size
])
Params.__doc__ = """Contact law and integration parameters (SI scalars).

Fields: ``dt``, ``gx``, ``gy``, ``gz``, ``law`` (``LAW_LINEAR`` / ``LAW_HERTZ``),
``kn``, ``kt_ratio`` (linear law), ``e_star``, ``g_star`` (Hertz-Mindlin), ``damping``,
``mu``, ``mu_wall``, ``mu_roll``, ``cap``.
"""

# --------------------------------------------------------------------------- kernel results
Contact = namedtuple("Contact", ["delta", "nx", "ny", "nz", "cx", "cy", "cz", "nevals"])
Contact.__doc__ = """Narrow-phase result of a pair or a body-wall contact (numba, scalars).

Fields: ``delta`` (overlap, m; <= 0: no contact), ``nx``, ``ny``, ``nz`` (unit normal,
from the other body / the wall towards the first body), ``cx``, ``cy``, ``cz``
(contact point, lab, m), ``nevals`` (contact-node evaluations).
"""

NodeSums = namedtuple("NodeSums", ["dmax", "sw", "gx", "gy", "gz", "px", "py", "pz", "nevals"])
NodeSums.__doc__ = """Penetrating nodes of one body in another (numba, scalars).

Fields: ``dmax`` (deepest penetration, m), ``sw`` (sum of penetrations, m), ``gx``,
``gy``, ``gz`` (penetration-weighted sum of the unit normals, lab), ``px``, ``py``,
``pz`` (penetration-weighted sum of the node positions, lab), ``nevals``.
"""

ContactForce = namedtuple("ContactForce", ["fx", "fy", "fz", "mx", "my", "mz", "energy", "cn"])
ContactForce.__doc__ = """Contact law result (numba, scalars).

Fields: ``fx``, ``fy``, ``fz`` (force on the first body, N), ``mx``, ``my``, ``mz``
(rolling and twisting torque on it, N m), ``energy`` (elastic, J), ``cn`` (normal
dashpot coefficient, kg/s).
"""

WallLoad = namedtuple("WallLoad", ["fx", "fy", "fz", "tx", "ty", "tz", "nevals"])
WallLoad.__doc__ = """Sum of the wall forces (N) and torques (N m, lab) on one body, and the
node evaluations (numba, scalars)."""


class DictView:
    """Read access in the stored dict form: ``obj[key]``, ``obj.get``, ``keys``, ``in``.

    For classes with a ``to_dict()`` (shapes, containers), so that code written
    against ``packing.h5``'s shape and container dicts reads the objects unchanged.
    """

    __slots__ = ()

    def __getitem__(self, key):
        return self.to_dict()[key]

    def get(self, key, default=None):
        return self.to_dict().get(key, default)

    def keys(self):
        return self.to_dict().keys()

    def __contains__(self, key):
        return key in self.to_dict()

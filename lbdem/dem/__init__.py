"""Rigid-body DEM: shapes, contacts, containers, time stepping.

Public API
----------
Material        density, contact law (linear / Hertz-Mindlin), restitution, friction
Container       ``box`` (flat floor, lateral periodic optional), ``periodic``, ``cylinder``
SphereShape, CylinderShape, LevelSetShape
                body shapes in their principal (body) frame
Simulation      bodies + container + material; ``add``, ``step``, ``run``

Modules: :mod:`.bodies` (shapes, mass properties, material, default stiffness),
:mod:`.contact` (numba contact laws and narrow phase), :mod:`.broadphase` (cell
lists), :mod:`.integrate` (velocity Verlet, rigid-body rotation), :mod:`.walls`
(containers), :mod:`.simulation` (the Simulation class), :mod:`.sleep` (resting grains
deep in a growing bed held fixed).
"""

from .bodies import CylinderShape, LevelSetShape, Material, SphereShape, quat_to_matrix, random_quaternions
from .simulation import Simulation
from .walls import Container

__all__ = ["Material", "Container", "SphereShape", "CylinderShape", "LevelSetShape", "Simulation",
           "quat_to_matrix", "random_quaternions"]

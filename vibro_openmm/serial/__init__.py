"""The independent serial engine (NumPy/SciPy, no OpenMM): the reference for every other engine.

See docs/design.md section 7 and docs/interfaces.md. Units: mm, ms, g.
"""

from .engine import SerialEngine
from .forces import compute_forces
from .integrators import INTEGRATORS

__all__ = ["SerialEngine", "compute_forces", "INTEGRATORS"]

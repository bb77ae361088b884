"""The OpenMM engine: DEMSystem -> openmm.System, the DEM CustomIntegrators, platforms, run loop.

See docs/design.md sections 3, 5, 6, ``docs/engine.md`` and ``docs/interfaces.md``. Units: mm, ms, g.
"""

from .builder import BuiltSystem, build_system
from .integrators import INTEGRATORS, make_integrator
from .platforms import available_platforms, choose_platform, default_platform
from .runner import GuardError, OpenMMEngine, load_checkpoint, save_checkpoint

__all__ = ["BuiltSystem", "build_system", "INTEGRATORS", "make_integrator", "available_platforms",
           "choose_platform", "default_platform", "GuardError", "OpenMMEngine", "load_checkpoint",
           "save_checkpoint"]

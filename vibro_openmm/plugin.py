"""The OpenMM plugin of vibro-openmm: loading it, and building its DEMContactForce from a DEMSystem.

Importing this module loads the compiled plugin (``vibro_openmm/_lib``): the API library with ctypes
(RTLD_GLOBAL), the kernel libraries through :func:`openmm.Platform.loadPluginLibrary` (so that the
Reference and CPU platforms, and CUDA/OpenCL where built, get the kernels), then the SWIG module.
:class:`DEMContactForce` is then an :class:`openmm.Force` that ``System.addForce`` accepts.

The force and its laws are defined in ``docs/model.md`` (sections 2-5, 7) and ``docs/plugin.md``.
Units: mm, ms, g (N, mJ, MPa, m/s, rad/ms).
"""

import ctypes
import glob
import os

import numpy as np
import openmm

from ._lib import LIBRARY_DIR
from .errors import UserError
from .events import events_from_flat


def _load_libraries():
    """Load the plugin's shared libraries once; return the list of kernel libraries loaded."""
    api = glob.glob(os.path.join(LIBRARY_DIR, "libVibroOpenMM.so*")) + \
        glob.glob(os.path.join(LIBRARY_DIR, "libVibroOpenMM.dylib"))
    if not api:
        raise ImportError(
            f"the vibro-openmm plugin library is not built: no libVibroOpenMM in {LIBRARY_DIR}; "
            "install the package with `pip install .` from the repository root")
    ctypes.CDLL(api[0], mode=ctypes.RTLD_GLOBAL)
    kernels = []
    for name in ("Reference", "OpenCL", "CUDA"):
        for path in glob.glob(os.path.join(LIBRARY_DIR, f"libVibroOpenMM{name}.*")):
            try:
                openmm.Platform.loadPluginLibrary(path)
                kernels.append(path)
            except Exception as error:  # a GPU library whose runtime is absent on this machine
                if name == "Reference":
                    raise ImportError(f"cannot load the plugin kernels {path}: {error}") from error
                LOAD_FAILURES[path] = str(error)
    return kernels


#: Kernel libraries that failed to load (path -> reason), e.g. CUDA kernels without a GPU driver.
LOAD_FAILURES = {}
KERNEL_LIBRARIES = _load_libraries()

from ._lib.dem_swig import DEMContactForce  # noqa: E402  (needs the libraries loaded above)

#: Scene names of the laws -> DEMContactForce enumeration values.
NORMAL_LAWS = {
    "hertz": DEMContactForce.Hertz,
    "hertz_kuwabara_kono": DEMContactForce.HertzKuwabaraKono,
    "hertz_tsuji": DEMContactForce.HertzTsuji,
    "linear": DEMContactForce.Linear,
}
TANGENTIAL_LAWS = {"none": DEMContactForce.TangentialNone, "coulomb": DEMContactForce.Coulomb}
ROLLING_LAWS = {"none": DEMContactForce.RollingNone, "constant": DEMContactForce.RollingConstant}

#: Relative margin added to the default cutoff.
CUTOFF_MARGIN = 0.02


def default_cutoff(system):
    """Cutoff distance between stored positions that finds every contact of ``system``, mm.

    The larger of 2 R_max (media pairs) and R_max + the largest reach of a boundary arc (a ball
    touching arc j has its centre within R + a_j sqrt(1 + R |kappa_j|) of P_j, docs/model.md 2a),
    plus a relative ``CUTOFF_MARGIN``.

    Parameters
    ----------
    system : DEMSystem

    Returns
    -------
    float
    """
    n = system.n_media
    if n == 0:
        raise UserError("system: n_media = 0; a DEMContactForce needs at least one medium particle")
    r_max = float(system.radius[:n].max())
    reach = float(system.radius[n:].max()) if system.n_boundary else 0.0
    return max(2.0 * r_max, r_max + reach) * (1.0 + CUTOFF_MARGIN)


def build_contact_force(system, include_elastic=True, cutoff=None):
    """Build the DEMContactForce of a DEMSystem (particles in the system's order).

    Parameters
    ----------
    system : DEMSystem
    include_elastic : bool
        Fused mode: the force computes the elastic normal term of media pairs too. With False, a
        CustomNonbondedForce must supply it (docs/plugin.md).
    cutoff : float, optional
        Cutoff between stored positions, mm; default :func:`default_cutoff`.

    Returns
    -------
    DEMContactForce
        Rotating bodies (``MotionLaw.rotates``) read their angle from the global parameter
        ``DEMContactForce.bodyAngleParameter(body)``.
    """
    table = system.table
    model = table.model
    for field, value, allowed in (("normal", model.normal, NORMAL_LAWS),
                                  ("tangential", model.tangential, TANGENTIAL_LAWS),
                                  ("rolling", model.rolling, ROLLING_LAWS)):
        if value not in allowed:
            raise UserError(f"contact model {field} = {value!r} is not supported by the plugin; "
                            f"use one of {sorted(allowed)}")
    n_types = table.n_types
    if system.type.min() < 0 or system.type.max() >= n_types:
        raise UserError(f"particle type: values {system.type.min()}..{system.type.max()} are outside "
                        f"the pair table's 0..{n_types - 1}; give every type a material")
    force = DEMContactForce(n_types)
    force.setNormalLaw(NORMAL_LAWS[model.normal])
    force.setTangentialLaw(TANGENTIAL_LAWS[model.tangential])
    force.setRollingLaw(ROLLING_LAWS[model.rolling])
    force.setIncludeElastic(bool(include_elastic))
    force.setCutoffDistance(float(default_cutoff(system) if cutoff is None else cutoff))
    for a in range(n_types):
        for b in range(a, n_types):
            force.setPairParameters(a, b, *(float(getattr(table, name)[a, b]) for name in
                                            ("e_star", "damping", "k_n", "mu", "gamma_t", "mu_r")))
    role = np.where(system.is_boundary, DEMContactForce.Boundary, DEMContactForce.Medium)
    for i in range(system.n_particles):
        force.addParticle(float(system.radius[i]), int(system.type[i]), int(role[i]),
                          int(system.body[i]), int(system.segment[i]),
                          float(system.normal_body[i, 0]), float(system.normal_body[i, 1]))
        if system.is_boundary[i]:
            force.setBoundaryArc(i, float(system.curvature[i]),
                                 *(float(v) for v in system.arc_start[i]),
                                 *(float(v) for v in system.arc_end[i]))
    for body, law in enumerate(system.motions):
        if law.rotates:
            force.setBodyRotates(body, True)
    return force


def drain_events(force, context):
    """Return and clear the finished contact events of a context as an EVENT_DTYPE array.

    Parameters
    ----------
    force : DEMContactForce
        The force as added to the context's System.
    context : openmm.Context
    """
    return events_from_flat(force.getEvents(context))


__all__ = ["DEMContactForce", "NORMAL_LAWS", "TANGENTIAL_LAWS", "ROLLING_LAWS", "default_cutoff",
           "build_contact_force", "drain_events", "KERNEL_LIBRARIES",
           "LOAD_FAILURES"]

"""The plugin's native ABM4 integrator (``DEMAdamsIntegrator``, docs/native.md) for a DEMSystem.

The native integrator takes exactly the steps of the CustomIntegrator of :mod:`.integrators`
(schemes ``abm4_pece`` and ``abm4_pec``: the explicit midpoint start-up, the predictor, corrector
and history shift, the kinematic boundary DOFs, gravity and drag, the event sample-time and body
angle parameters) in compiled kernels. It is built from the same data as
:func:`.integrators.dof_layout`: per particle the mass, inertia and drag, per boundary
pseudo-particle its body and body-frame offset X - c, per body the centre and the motion-law
harmonics with their values at t = 0. Kernels exist on every platform of :data:`NATIVE_PLATFORMS`:
Reference and CPU (plugin/platforms/reference), OpenCL and CUDA (one common kernel,
plugin/platforms/common; docs/native.md).

Units: mm, ms, g; m/s; rad, rad/ms.
"""

import numpy as np

#: Schemes the native integrator implements (others use the CustomIntegrator).
NATIVE_SCHEMES = ("abm4_pece", "abm4_pec")
#: Platforms with a native integrator kernel.
NATIVE_PLATFORMS = ("Reference", "CPU", "OpenCL", "CUDA")


def native_unavailable(scheme, platform_name):
    """Why the native integrator cannot run ``scheme`` on a platform (None when it can).

    Parameters
    ----------
    scheme : str
    platform_name : str
        OpenMM platform name.

    Returns
    -------
    str or None
    """
    if scheme not in NATIVE_SCHEMES:
        return f"scheme {scheme!r} has no native kernel (native: {NATIVE_SCHEMES})"
    if platform_name not in NATIVE_PLATFORMS:
        return (f"platform {platform_name} has no native integrator kernel "
                f"(native: {NATIVE_PLATFORMS})")
    try:
        from .. import plugin  # noqa: F401  (loads the kernel libraries)
        from .._lib.dem_swig import DEMAdamsIntegrator  # noqa: F401
    except ImportError as error:
        return f"the plugin with DEMAdamsIntegrator cannot be loaded ({error})"
    return None


def make_native_integrator(system, scheme, dt, rotation=True, sample_parameter=None,
                           angle_parameters=None):
    """Build the native integrator of a scheme for a DEMSystem.

    Parameters
    ----------
    system : DEMSystem
        Masses, inertias, gravity, drag, motion laws, boundary body frames, start time
        ``system.time``.
    scheme : {"abm4_pece", "abm4_pec"}
    dt : float
        Time step, ms.
    rotation : bool
        Integrate the media rotation DOFs.
    sample_parameter : str, optional
        Name of the plugin's event sample-time parameter (None without the plugin force).
    angle_parameters : dict of int -> str, optional
        Rotating body id -> name of its angle parameter in the plugin force.

    Returns
    -------
    DEMAdamsIntegrator
    """
    from .. import plugin  # noqa: F401  (loads the kernel libraries)
    from .._lib.dem_swig import DEMAdamsIntegrator

    if scheme not in NATIVE_SCHEMES:
        raise ValueError(f"scheme {scheme!r} has no native integrator; use one of {NATIVE_SCHEMES}")
    mode = DEMAdamsIntegrator.PECE if scheme == "abm4_pece" else DEMAdamsIntegrator.PEC
    integrator = DEMAdamsIntegrator(float(dt), mode, float(system.time))
    integrator.setGravity(float(system.gravity[0]), float(system.gravity[1]))
    integrator.setRotation(bool(rotation))
    if sample_parameter is not None:
        integrator.setSampleTimeParameter(sample_parameter)
    for law in system.motions:
        body = integrator.addBody(*(float(c) for c in law.centre))
        integrator.setBodyRamp(body, float(law.ramp))
        for h in law.translation:
            d0 = h.displacement(0.0, law.ramp)
            integrator.addTranslationHarmonic(body, float(h.amplitude[0]), float(h.amplitude[1]),
                                              float(h.omega), float(h.phase[0]), float(h.phase[1]),
                                              float(d0[0]), float(d0[1]))
        if law.rotates:
            for h in law.rotation:
                integrator.addRotationHarmonic(body, float(h.amplitude), float(h.omega),
                                               float(h.phase), float(h.angle(0.0, law.ramp)))
    for body, name in (angle_parameters or {}).items():
        integrator.setBodyAngleParameter(int(body), name)
    inertia = system.inertia
    for row in range(system.n_particles):
        boundary = bool(system.is_boundary[row])
        body, rel = -1, np.zeros(2)
        if boundary:
            body = int(system.body[row])
            rel = system.body_frame[row] - np.asarray(system.motions[body].centre, dtype=float)
        integrator.addParticle(boundary, body, float(rel[0]), float(rel[1]),
                               float(system.mass[row]), float(inertia[row]),
                               float(system.drag_linear), float(system.drag_angular))
    return integrator

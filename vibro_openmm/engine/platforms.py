"""Choice of the OpenMM platform and its precision.

Platforms, fastest first: CUDA, OpenCL, CPU, Reference. The automatic choice takes CUDA where it
is installed and a GPU answers, else OpenCL on a GPU device (an OpenCL that only drives the CPU,
such as PoCL, is skipped: the CPU platform is faster there), else CPU. Precision (``single``,
``mixed``, ``double``) is a property of CUDA and OpenCL only; the Reference platform is always
double and the CPU platform computes its own forces in mixed precision. The default precision is
``double``: docs/design.md section 6 shows that float32 positions resolve contact overlaps poorly, and
on an H100 double costs about 25% over mixed. A device (one GPU of several) is pinned with the
``DeviceIndex`` context property of CUDA and OpenCL (:func:`device_properties`).
"""

from functools import lru_cache

import openmm

from ..errors import UserError

#: Platform names, fastest first.
PLATFORMS = ("CUDA", "OpenCL", "CPU", "Reference")
#: Precision names of CUDA and OpenCL.
PRECISIONS = ("single", "mixed", "double")
#: Default precision where the platform offers a choice.
DEFAULT_PRECISION = "double"
#: The fixed precision of the platforms without a Precision property.
NATIVE_PRECISION = {"CPU": "mixed", "Reference": "double"}


def available_platforms():
    """Names of the OpenMM platforms installed here, in :data:`PLATFORMS` order."""
    names = {openmm.Platform.getPlatform(i).getName() for i in range(openmm.Platform.getNumPlatforms())}
    return [name for name in PLATFORMS if name in names]


@lru_cache(maxsize=None)
def _works_on_gpu(name):
    """Whether platform ``name`` can create a context on a GPU device here (probed once)."""
    system = openmm.System()
    system.addParticle(1.0)
    try:
        context = openmm.Context(system, openmm.VerletIntegrator(1.0),
                                 openmm.Platform.getPlatformByName(name))
    except Exception:  # noqa: BLE001 - no usable device: the platform is skipped
        return False
    if name == "OpenCL":
        platform = context.getPlatform()
        label = (platform.getPropertyValue(context, "OpenCLPlatformName") + " "
                 + platform.getPropertyValue(context, "OpenCLDeviceName")).lower()
        return not any(word in label for word in ("portable computing language", "pthread", "cpu"))
    return True


def default_platform():
    """The automatic choice: CUDA, else OpenCL on a GPU, else CPU (Reference if nothing else)."""
    installed = available_platforms()
    for name in ("CUDA", "OpenCL"):
        if name in installed and _works_on_gpu(name):
            return name
    return "CPU" if "CPU" in installed else "Reference"


def choose_platform(name=None, precision=None):
    """Return an OpenMM platform and its context properties.

    Parameters
    ----------
    name : str, optional
        One of :data:`PLATFORMS` (case-insensitive); default :func:`default_platform`.
    precision : str, optional
        One of :data:`PRECISIONS` for CUDA and OpenCL (default :data:`DEFAULT_PRECISION`); for CPU
        and Reference only their native precision (:data:`NATIVE_PRECISION`) may be named.

    Returns
    -------
    platform : openmm.Platform
    properties : dict
        Context properties (``Precision`` where it applies).
    precision : str
        The precision the platform will use.

    Raises
    ------
    UserError
        When the platform is not installed or the precision does not exist or cannot be chosen.
    """
    installed = available_platforms()
    if name is None:
        name = default_platform()
    canonical = {p.lower(): p for p in PLATFORMS}.get(str(name).lower())
    if canonical is None:
        raise UserError(f"platform = {name!r} is not an OpenMM platform; use one of {list(PLATFORMS)} "
                        f"(installed here: {installed})")
    if canonical not in installed:
        hint = " (pip install openmm-cuda-12 or openmm-cuda-13 for CUDA)" if canonical == "CUDA" else ""
        raise UserError(f"platform = {name!r} is not available on this machine; the available "
                        f"platforms are {installed}{hint}")
    if precision is not None and precision not in PRECISIONS:
        raise UserError(f"precision = {precision!r} is not known; use one of {list(PRECISIONS)}")
    properties = {}
    if canonical in NATIVE_PRECISION:
        native = NATIVE_PRECISION[canonical]
        if precision is not None and precision != native:
            raise UserError(f"precision = {precision!r} cannot be chosen on the {canonical} platform, "
                            f"which always computes in {native} precision; leave precision unset "
                            f"or use the CUDA or OpenCL platform")
        used = native
    else:
        used = precision or DEFAULT_PRECISION
        properties["Precision"] = used
    return openmm.Platform.getPlatformByName(canonical), properties, used


#: Platforms whose contexts take a ``DeviceIndex`` property.
DEVICE_PLATFORMS = ("CUDA", "OpenCL")


def device_properties(platform_name, device_index):
    """Context properties that pin a device on ``platform_name``, and a note when there is none.

    Parameters
    ----------
    platform_name : str
        A canonical name of :data:`PLATFORMS`.
    device_index : int or None
        Index of the device among those the platform sees (with ``CUDA_VISIBLE_DEVICES`` set,
        among the visible ones); None: the platform's own choice.

    Returns
    -------
    properties : dict
        ``{"DeviceIndex": "N"}`` on CUDA and OpenCL, else empty.
    note : str or None
        Why the index was ignored (CPU and Reference have no device to choose).
    """
    if device_index is None:
        return {}, None
    if platform_name in DEVICE_PLATFORMS:
        return {"DeviceIndex": str(int(device_index))}, None
    return {}, (f"device index {int(device_index)} ignored: the {platform_name} platform has no "
                "device to choose (DeviceIndex applies to CUDA and OpenCL)")

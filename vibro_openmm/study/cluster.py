"""GPU and cluster placement: the GPUs found here, a local dask cluster, each worker's device.

:func:`discover_devices` counts the GPUs OpenMM can use (``DeviceIndex`` numbering),
:func:`start_cluster` starts a local dask.distributed cluster (one worker per GPU, else one per
core) and maps each worker to its device, and :func:`worker_device` tells a task on a worker which
device to use.
"""

import os
import subprocess

from ..errors import UserError


def discover_devices(platform=None):
    """Indices of the GPUs OpenMM can use here (as its ``DeviceIndex`` counts them).

    In order: ``CUDA_VISIBLE_DEVICES`` where set (its entries, renumbered from 0 as CUDA does),
    else the GPUs ``nvidia-smi -L`` lists, else the devices the default OpenMM GPU platform
    accepts. None where ``platform`` is CPU or Reference or no GPU platform works.

    Parameters
    ----------
    platform : str, optional
        The study's platform.

    Returns
    -------
    list of int
    """
    from ..engine import platforms
    if platform in ("CPU", "Reference"):
        return []
    visible = os.environ.get("CUDA_VISIBLE_DEVICES")
    if visible is not None:
        entries = [e for e in visible.split(",") if e.strip()]
        if entries and entries[0].strip().startswith("-"):
            entries = []                          # "-1": CUDA sees no device
        return list(range(len(entries)))
    try:
        listing = subprocess.run(["nvidia-smi", "-L"], capture_output=True, text=True,
                                 timeout=30, check=False).stdout
        gpus = [line for line in listing.splitlines() if line.startswith("GPU ")]
        if gpus:
            return list(range(len(gpus)))
    except (OSError, subprocess.SubprocessError):
        pass
    name = platform or platforms.default_platform()
    if name not in platforms.DEVICE_PLATFORMS:
        return []
    return _probe_devices(name)


def _probe_devices(name, limit=16):
    """Device indices that platform ``name`` accepts, probed with one-particle contexts."""
    import openmm
    found = []
    for k in range(limit):
        system = openmm.System()
        system.addParticle(1.0)
        try:
            openmm.Context(system, openmm.VerletIntegrator(1.0),
                           openmm.Platform.getPlatformByName(name), {"DeviceIndex": str(k)})
        except Exception:  # noqa: BLE001 - the first refused index ends the list
            break
        found.append(k)
    return found


def worker_device(device_map=None):
    """The device index of the dask worker this runs on, or None.

    From ``device_map`` (worker name -> device index, set by the local cluster of
    :func:`~vibro_openmm.study.run_study`), else the worker's ``VIBRO_DEVICE_INDEX`` environment
    variable (for workers started by hand on a cluster, one per GPU), else None (the platform's
    choice; with ``CUDA_VISIBLE_DEVICES`` naming one GPU per worker, that one).
    """
    name = worker_name()
    if device_map and name in device_map:
        return device_map[name]
    env = os.environ.get("VIBRO_DEVICE_INDEX")
    return int(env) if env not in (None, "") else None


def worker_name():
    """The name of the dask worker running the caller, None outside one (or without dask)."""
    try:
        from distributed import get_worker
        return get_worker().name
    except (ImportError, ValueError):
        return None


def distributed_module():
    """The ``distributed`` module, or a UserError saying how to install it."""
    try:
        import distributed
    except ImportError:
        raise UserError("studies need dask.distributed: pip install \"vibro-openmm[study]\" (or "
                        "pip install \"dask[distributed]\")") from None
    return distributed


def start_cluster(workers=0, devices=None, platform=None):
    """A local dask cluster for a study, and the device of each worker.

    Parameters
    ----------
    workers : int
        Number of workers (0: one per device, else one per core).
    devices : list of int, optional
        GPU indices to use, one worker each (default :func:`discover_devices`). On the CPU
        platform a list still gives one worker per entry, each passing its index to the engine
        (which ignores it there, and says so): the way to try GPU placement without GPUs.
    platform : str, optional

    Returns
    -------
    cluster : distributed.LocalCluster
    device_map : dict
        Worker name -> device index (empty without devices).
    """
    distributed = distributed_module()
    import logging
    devices = discover_devices(platform) if devices is None else [int(d) for d in devices]
    cores = os.cpu_count() or 1
    if devices:
        if workers and workers < len(devices):
            devices = devices[:workers]
        elif workers > len(devices):
            raise UserError(f"--workers {workers}: there are {len(devices)} GPU(s) "
                            f"({devices}), one worker each; give at most {len(devices)}")
        n = len(devices)
    else:
        n = workers or cores
    # each worker's OpenMM CPU platform gets its share of the cores; a task's errors come back in
    # its record, so the workers' own log (heartbeats to a scheduler shutting down) stays quiet
    env = {"OPENMM_CPU_THREADS": str(max(1, cores // n)), "DASK_LOGGING__DISTRIBUTED": "critical"}
    cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=logging.ERROR,
                                       env=env)
    names = sorted(cluster.workers)
    return cluster, ({name: dev for name, dev in zip(names, devices)} if devices else {})

#!/bin/bash
# Set up vibro-openmm on the GPU machine (Python 3.12, CUDA 13, no network), from the OpenMM and
# dependency wheels in .whl/ (downloaded beforehand with pip download, carried with the working tree).
# Source it from the repository root:   source scripts/device/setup.sh
# It installs the wheels into /tmp/site, builds and installs the package into /tmp/vo, and exports
# PYTHONPATH and PATH for both. Build log: $OUT/build.log. On a machine still warm from a call
# that built the same snapshot (the file SNAPSHOT, written beside the sources by whoever made the
# snapshot, equal to /tmp/vo/SNAPSHOT) the install and build are skipped.
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT"
if [ -s SNAPSHOT ] && cmp -s SNAPSHOT /tmp/vo/SNAPSHOT; then
    echo "setup: snapshot $(cat SNAPSHOT) already built in /tmp/vo"
else
    python3 -m pip install -q --no-index --no-deps --no-compile --target /tmp/site .whl/*.whl
    export PYTHONPATH=/tmp/site PATH=/tmp/site/bin:$PATH
    rm -rf /tmp/vo  # pip --target keeps what an earlier build left there
    if ! python3 -m pip install --no-build-isolation --no-deps --target /tmp/vo . >"$OUT/build.log" 2>&1; then
        tail -60 "$OUT/build.log"
        return 1 2>/dev/null || exit 1
    fi
    [ -s SNAPSHOT ] && cp SNAPSHOT /tmp/vo/SNAPSHOT
fi
export PYTHONPATH=/tmp/vo:/tmp/site PATH=/tmp/vo/bin:/tmp/site/bin:$PATH
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader | tee "$OUT/gpu.txt"
python3 - <<'PY' | tee "$OUT/platforms.txt"
import openmm
from vibro_openmm import plugin
print("OpenMM", openmm.__version__, [openmm.Platform.getPlatform(i).getName()
                                     for i in range(openmm.Platform.getNumPlatforms())])
print("plugin kernels:", plugin.KERNEL_LIBRARIES, "load failures:", plugin.LOAD_FAILURES)
PY

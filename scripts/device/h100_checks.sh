#!/bin/bash
# The CUDA checks on the H100 (run from the repository root on the device), one call each:
#   bash scripts/device/h100_checks.sh          issues 3, 4 and 7: plugin forces/torques/events
#       against NumPy on CUDA, engine trajectories against the serial engine on CUDA, validation
#       cases on CUDA, the force-evaluation benchmark, a short demo. About 8 minutes.
#   bash scripts/device/h100_checks.sh native   issue 11: the native integrator's CUDA kernel
#       against the Reference platform and the CustomIntegrator (tests/test_native_opencl.py on
#       CUDA), then scripts/bench_native.py on CUDA mixed (native and CustomIntegrator in the same
#       run) at 10,000 and 1,000,000 media. 8 minutes of limits, plus the setup.
# Results under $OUT; they are copied into benchmarks/ (see benchmarks/README.md).
set -u
source scripts/device/setup.sh || exit 1
if [ "${1:-}" = native ]; then
    VIBRO_GPU_PLATFORM=CUDA timeout 120 python3 -m pytest -q -p no:cacheprovider \
        tests/test_native_opencl.py 2>&1 | tail -8 | tee "$OUT/test_native_cuda.txt"
    timeout 120 python3 scripts/bench_native.py --platform CUDA --precision mixed --steps 2000 \
        --repeats 3 --check-steps 200 --output "$OUT/native_cuda.json" 2>&1 | tail -8
    # 1e6: four engines of about 30 s setup each (System and integrator built in Python)
    timeout 240 python3 scripts/bench_native.py --platform CUDA --precision mixed --media 1000000 \
        --steps 100 --repeats 2 --check-steps 0 --output "$OUT/native_cuda_1m.json" 2>&1 | tail -8
    exit 0
fi
VIBRO_GPU_PLATFORM=CUDA timeout 150 python3 -m pytest -q -p no:cacheprovider tests/test_plugin_opencl.py 2>&1 | tail -6 | tee "$OUT/test_plugin_cuda.txt"
timeout 120 python3 -m pytest -q -p no:cacheprovider tests/test_engine.py -k CUDA 2>&1 | tail -6 | tee "$OUT/test_engine_cuda.txt"
timeout 100 python3 scripts/bench_plugin_force.py --platform CUDA --precision mixed \
    --output "$OUT/plugin_force_cuda_mixed.json" 2>&1 | tail -8
timeout 150 python3 -m vibro_openmm.cli validate --engine openmm --platform CUDA --precision mixed \
    --case hertz_impact --case restitution --case oblique_impact --case vibrating_plate --json \
    > "$OUT/validate_cuda_mixed.json" 2> "$OUT/validate_cuda.err"
python3 -c "import json; d=json.load(open('$OUT/validate_cuda_mixed.json')); print('validate CUDA mixed:', sum(c['passed'] for c in d), 'of', len(d), 'passed')" 2>&1 | tee -a "$OUT/test_engine_cuda.txt"
( time timeout 170 python3 -m vibro_openmm.cli demo --platform CUDA --duration 10ms --progress jsonl \
    --out /tmp/demo ) > "$OUT/demo_cuda.jsonl" 2> "$OUT/demo_cuda.err"
tail -2 "$OUT/demo_cuda.jsonl"; tail -12 "$OUT/demo_cuda.err"
cp /tmp/demo/summary.md "$OUT/demo_summary.md" 2>/dev/null

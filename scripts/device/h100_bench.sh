#!/bin/bash
# The GPU benchmarks of accuracy, stability, scaling and model economy on the H100 (run from the repository root on the device machine):
#   bash scripts/device/h100_bench.sh
# It sources scripts/device/setup.sh, then runs, each under its own time limit so that the whole
# takes less than 8 minutes of wall time (7.25 min of limits plus the setup), writing JSON and PNG
# (copy them to benchmarks/):
#   scaling_h100.json/.png      2-D beds 1e3..1e5 on CUDA mixed, serial, OpenCL mixed, CPU (1e4 at
#                               most), full model and the stock Hertz ceiling; the demo rib scene
#   scaling_h100_1m.json/.png   1e6 particles: CUDA mixed (full and ceiling) and serial
#   economy_h100*.json/.png     cost of each part of the model, builder reasons; precisions
#   accuracy_h100.json/.png     error against cost on CUDA single/mixed/double
# A script stopped by its limit keeps the records written so far (JSON written after every record).
# Everything is written to /tmp/results_bench and packed after every step into
# $OUT/results_bench.tgz (a device call brings back at most 8 files: the first run of this script
# lost its scaling records that way).
set -u
PACK="${OUT:-/tmp/out}/results_bench.tgz"
export OUT=/tmp/results_bench
mkdir -p "$OUT"
source scripts/device/setup.sh || { tar czf "$PACK" -C "$OUT" .; exit 1; }
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1  # the serial engine on one core
run() {  # run LIMIT_S LOGNAME command...
    local limit=$1 log=$2; shift 2
    echo "== $* (limit ${limit}s)" | tee -a "$OUT/h100_bench.log"
    timeout "$limit" "$@" 2>&1 | grep -v "unsupported OpenCL" | tee "$OUT/$log.txt" | tail -40
    echo "== exit ${PIPESTATUS[0]}, $(date -u +%T)" | tee -a "$OUT/h100_bench.log"
    tar czf "$PACK" -C "$OUT" .
}
date -u +%T | tee "$OUT/h100_bench.log"
run 110 scaling python3 scripts/bench_scaling.py --out "$OUT" --tag _h100 \
    --sizes 1000 10000 100000 --engines CUDA:mixed serial OpenCL:mixed CPU:mixed \
    --limits CPU:mixed=10000 serial=100000 --scenes demo --block-s 0.4
# 1e6: OpenMMEngine setup is slow there (the integrator's per-DOF arrays go through Python Vec3
# lists: about 0.2 ms per particle here), so only CUDA and the serial reference
run 150 scaling_1m python3 scripts/bench_scaling.py --out "$OUT" --tag _h100_1m \
    --sizes 1000000 --engines CUDA:mixed serial --limits serial=1000000 --block-s 0.4
run 45 economy python3 scripts/bench_economy.py --out "$OUT" --tag _h100 --size 100000 \
    --engines CUDA:mixed --block-s 0.3
run 30 economy_precision python3 scripts/bench_economy.py --out "$OUT" --tag _h100_precision \
    --size 100000 --engines CUDA:single CUDA:double --variants stock_hertz full --block-s 0.3
run 100 accuracy python3 scripts/bench_accuracy.py --out "$OUT" --tag _h100 \
    --engines CUDA:single CUDA:mixed CUDA:double --bed-engines CUDA:mixed CUDA:double \
    --ref-engine CUDA:double --bed-size 2000 --bed-ms 2 --bed-ref-divisor 400 \
    --divisors 10 20 35 50 100 200 --bed-divisors 20 50 100
# charts of scripts stopped by their limit, from the records they wrote
python3 - "$OUT" <<'PY'
import glob, json, os, sys
sys.path.insert(0, "scripts")
import bench_accuracy, bench_economy, bench_scaling  # noqa: E401
for path in glob.glob(os.path.join(sys.argv[1], "*_h100*.json")):
    png = path[:-5] + ".png"
    stem = os.path.basename(path).split("_h100")[0]
    plot = {"scaling": bench_scaling.plot, "economy": bench_economy.plot,
            "accuracy": bench_accuracy.plot}.get(stem)
    if plot and not os.path.exists(png):
        with open(path) as f:
            records = json.load(f)
        if records:
            plot([r for r in records if not str(r.get("model", "")).startswith("scene:")], png)
PY
# the issue's target numbers (rib scene steps/s, 1e6 particle-steps/s, ceiling ratio, speed-ups)
python3 - "$OUT" <<'PY' | tee "$OUT/targets_h100.json"
import glob, json, os, sys
sys.path.insert(0, "scripts")
import bench_scaling
records = []
for path in glob.glob(os.path.join(sys.argv[1], "scaling_h100*.json")):
    with open(path) as f:
        records += json.load(f)
print(json.dumps(bench_scaling.targets(records), indent=2))
PY
date -u +%T | tee -a "$OUT/h100_bench.log"
tar czf "$PACK" -C "$OUT" .

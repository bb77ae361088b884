#!/bin/bash
# Everything this project measures on the GPU machine, in stages of one device call each
# (run from the repository root on the device, with .whl carried; results under $OUT, copied into
# benchmarks/ afterwards, see benchmarks/README.md):
#
#   bash scripts/device/h100_session.sh correct   correctness on CUDA: the CUDA tests of the plugin
#       (forces, torques, events against NumPy), the engine (trajectories against the serial
#       engine), the native integrator (against Reference and the CustomIntegrator) and batched
#       sections; every validation case on CUDA in double, and the non-convergence cases in mixed.
#   bash scripts/device/h100_session.sh speed     the speed targets: the native integrator against
#       the CustomIntegrator at 1e4 and 1e6 media, the force evaluation against the elastic-only
#       CustomNonbondedForce, 20 sections batched against one at a time, the demo on CUDA.
#   bash scripts/device/h100_session.sh probe     the GPU-kernel and engine tests (with the engine's
#       CUDA statistics against the serial engine) and the per-step cost
#       by difference (scripts/device/step_cost_probe.py: full model, full without event samples,
#       full without the walls, stock Hertz ceiling at 1e3, 1e4, 1e6 media): where a step's time goes; and the worst
#       overlaps of the 1e6 bed every 25 steps (scripts/device/overlap_probe.py: CUDA reached 0.01 R
#       where CPU and PoCL stay at 0.0018 R); a kernel census under ncu
#       (scripts/device/kernel_census.py: 1e3 media, full model and stock ceiling; 1e6, full model:
#       launches and kernel time per step; read with scripts/device/census_summary.py).
#   bash scripts/device/h100_session.sh records   the records of the GPU targets in one call:
#       scaling 1e3-1e5 and the demo rib scene (CUDA mixed, full and stock ceiling, serial), 1e6
#       (CUDA and serial), 20 sections batched, native against custom at 1e4, one force evaluation.
#   bash scripts/device/h100_session.sh final     one call after a kernel change: the CUDA tests, the
#       step cost (full and ceiling), scaling 1e3 and 1e4 (CUDA and serial) with the rib scene
#       (skipped with FINAL_SCALING=0, where the call's time is short), 1e6 (CUDA only), batch,
#       native against custom, the impact-speed validation case on CUDA.
#   bash scripts/device/h100_session.sh issues    the GPU target records, most needed first
#       (for a call that may be cut short): the CUDA tests, the 1e6 step cost (full and ceiling)
#       and scaling, native against custom at 1e4, the impact-speed case, the engine tests, 20
#       sections batched.
#   bash scripts/device/h100_session.sh short     for the last 5 minutes of device time: the 1e6
#       step cost (full model), the CUDA tests, the 1e6 scaling, the 986-media step against the
#       ceiling in blocks of 1,000 and 3,000 steps, the 1e6 step with the media in a random order.
#   bash scripts/device/h100_session.sh check     after a kernel change: the CUDA tests, native
#       against custom at 1e6 and 1e4, the engine's and the batch's CUDA tests, the impact case.
#   bash scripts/device/h100_session.sh cases     every validation case on CUDA in double, the demo.
#   bash scripts/device/h100_session.sh sort      the CUDA tests, then the 1e6 bed in a random order
#       before and after the native integrator's spatial sort (scripts/device/sort_probe.py).
#   bash scripts/device/h100_session.sh sweep     the pair kernel's work items per atom against the
#       step cost at 1e6, 1e4, the rib scene and 1e3 (scripts/device/kernel_sweep.py), then under
#       ncu: the kernel census of the 1e6 bed and the pair kernel's full section set at 1e6.
#   bash scripts/device/h100_session.sh statistics   the CUDA tests of the statistics: the plugin's
#       and the native integrator's, then the surface contacts, the ramp and the engine on CUDA;
#       the cost of the event samples and contact merging at the rib scene's size (full model
#       against full without event samples, interleaved blocks); the demo on CUDA run until
#       converged (at most 300 ms: the observation window opens at 200 ms, so 3 whole periods),
#       its summary and provenance (convergence, settling, wall time).
#   bash scripts/device/h100_session.sh softening_small   softened moduli on a small section: the
#       small bed at stiffness_scale 1, 0.3, 0.1, 0.03, 0.01 for 1.2 s each
#       (scripts/bench_softening.py, five runs at a time on the GPU).
#   bash scripts/device/h100_session.sh softening_demo    the CUDA tests of the plugin, the native
#       integrator and the engine, then softened moduli on the demo: scales 1 and 0.1 for 400 ms
#       each, two at a time.
#   bash scripts/device/h100_session.sh arcs      after a change of the boundary contact: the CUDA
#       tests of the plugin, the native integrator, the guard, the surface contacts, the ramp and
#       the engine; then the demo on CUDA until its part-level answer converges (the rest of the
#       call), its summary and provenance.
#   bash scripts/device/h100_session.sh all       the most telling steps of both in one call, most
#       important first (for when only one call can be had): the GPU-kernel tests, native against
#       custom at 1e4, the engine tests, the demo, 20 sections batched, validation in double,
#       native at 1e6.
#
# Each step runs under its own time limit so that a stage ends inside the 600 s of a call
# (about 90 s of setup, then at most 480 s of limits). Every step writes its own files into
# /tmp/results, packed after each step into $OUT/results_<stage>.tgz (a call brings back at most
# 8 files, and a stage stopped by the call's limit still brings back what it finished).
set -u
export PYTHONUNBUFFERED=1
stage=${1:-}
PACK="${OUT:-/tmp/out}/results_$stage.tgz"
export OUT=/tmp/results
source scripts/device/setup.sh || { tar czf "$PACK" -C "$OUT" .; exit 1; }
step() {  # step LIMIT_S NAME command...: output to $OUT/NAME.txt, last lines shown, packed
    local limit=$1 name=$2; shift 2
    echo "== $name ($(date -u +%T), limit ${limit}s): $*"
    timeout "$limit" "$@" > "$OUT/$name.txt" 2>&1
    echo "== $name: exit $?"
    grep -v "unsupported OpenCL" "$OUT/$name.txt" | tail -4
    tar czf "$PACK" -C "$OUT" .
}
# Steps that several stages run, each under the stage's limit (s):
demo_records() {  # the summary and provenance of the demo run in /tmp/demo_conv
    cp /tmp/demo_conv/summary.md "$OUT/demo_conv_summary.md" 2>/dev/null
    python3 -c 'import json, sys; from vibro_openmm.results import read_results
json.dump(read_results(sys.argv[1]).provenance, open(sys.argv[2], "w"), indent=1,
          default=lambda v: v.item() if hasattr(v, "item") else str(v))' \
        /tmp/demo_conv/results.h5 "$OUT/demo_conv_provenance.json" 2>&1 | tail -3
}
tests_cuda() {  # the plugin's and the native integrator's tests on CUDA
    step "$1" tests_cuda env VIBRO_GPU_PLATFORM=CUDA python3 -m pytest -q -p no:cacheprovider \
        tests/test_plugin_opencl.py tests/test_native_opencl.py
}
test_engine_cuda() {  # the engine's CUDA trajectories against the serial engine
    step "$1" test_engine_cuda python3 -m pytest -q -p no:cacheprovider tests/test_engine.py -k CUDA
}
native_cuda() {  # native ABM4 against the CustomIntegrator at 1e4 media
    step "$1" native_cuda python3 scripts/bench_native.py --platform CUDA --precision mixed \
        --steps 2000 --repeats 3 --check-steps 200 --output "$OUT/native_cuda.json"
}
native_cuda_1m() {  # the same at 1e6 media, no check run
    step "$1" native_cuda_1m python3 scripts/bench_native.py --platform CUDA --precision mixed \
        --media 1000000 --steps 400 --repeats 2 --check-steps 0 --output "$OUT/native_cuda_1m.json"
}
batch_h100() {  # 20 sections of 1e4 batched against one at a time; LIMIT BATCH_SIZES...
    local limit=$1; shift
    step "$limit" batch_h100 python3 scripts/bench_batch.py --sections 20 --particles 10000 \
        --batch-sizes "$@" --sequential 2 --platform CUDA --precision mixed --steps 1000 \
        --tag _h100 --out "$OUT"
}
scaling_1m_cuda() {  # the 1e6 bed in bench_scaling's blocks, CUDA only
    step "$1" scaling_1m python3 scripts/bench_scaling.py --out "$OUT" --tag _h100_1m \
        --sizes 1000000 --engines CUDA:mixed --block-s 0.4
}
validate_cuda_double() {  # every verification case on CUDA in double
    step "$1" validate_cuda_double python3 -m vibro_openmm.cli validate --engine openmm \
        --platform CUDA --precision double
}
demo_cuda() {  # the demo on CUDA, 20 ms of vibration, and its summary
    step "$1" demo_cuda python3 -m vibro_openmm.cli demo --platform CUDA --duration 20ms \
        --progress jsonl --out /tmp/demo
    cp /tmp/demo/summary.md "$OUT/demo_summary.md" 2>/dev/null
    tar czf "$PACK" -C "$OUT" .
}
validate_impact_cuda() {  # the impact-speed verification case on CUDA, mixed
    step "$1" validate_impact_cuda python3 -m vibro_openmm.cli validate --engine openmm \
        --platform CUDA --precision mixed --case impact_speed
}
case "$stage" in
correct)
    tests_cuda 110
    step 40 test_batch_cuda env VIBRO_GPU_PLATFORM=CUDA python3 -m pytest -q -p no:cacheprovider \
        tests/test_batch.py -k gpu_kernels
    test_engine_cuda 90
    validate_cuda_double 150
    step 80 validate_cuda_mixed python3 -m vibro_openmm.cli validate --engine openmm \
        --platform CUDA --precision mixed --case hertz_impact --case restitution \
        --case oblique_impact --case vibrating_plate --case energy
    ;;
speed)
    native_cuda 70
    native_cuda_1m 150
    step 40 plugin_force_cuda python3 scripts/bench_plugin_force.py --platform CUDA \
        --precision mixed --output "$OUT/plugin_force_cuda_mixed.json"
    batch_h100 90 5 20
    demo_cuda 130
    ;;
probe)
    tests_cuda 60
    test_engine_cuda 90
    step 130 step_cost python3 scripts/device/step_cost_probe.py --platform CUDA --precision mixed \
        --sizes 1000 10000 1000000 --output "$OUT/step_cost_h100.json"
    for variant in full stock_hertz; do
        step 35 "census_$variant" ncu --metrics gpu__time_duration.sum --csv \
            --log-file "$OUT/census_$variant.csv" --launch-skip 3000 --launch-count 500 \
            python3 scripts/device/kernel_census.py --media 1000 --variant $variant --steps 400
    done
    step 70 census_full_1m ncu --metrics gpu__time_duration.sum --csv \
        --log-file "$OUT/census_full_1m.csv" --launch-skip 1000 --launch-count 60 \
        python3 scripts/device/kernel_census.py --media 1000000 --variant full --steps 120
    step 60 overlap_1m python3 scripts/device/overlap_probe.py --media 1000000 --platform CUDA \
        --steps 300 --every 25
    ;;
records)
    export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1  # the serial engine on one core
    step 110 scaling python3 scripts/bench_scaling.py --out "$OUT" --tag _h100 \
        --sizes 1000 10000 100000 --engines CUDA:mixed serial --limits serial=100000 \
        --scenes demo --block-s 0.4
    step 150 scaling_1m python3 scripts/bench_scaling.py --out "$OUT" --tag _h100_1m \
        --sizes 1000000 --engines CUDA:mixed serial --limits serial=1000000 --block-s 0.4
    batch_h100 70 20
    native_cuda 70
    step 40 plugin_force_cuda python3 scripts/bench_plugin_force.py --platform CUDA \
        --precision mixed --output "$OUT/plugin_force_cuda_mixed.json"
    ;;
final)
    tests_cuda 90
    test_engine_cuda 50
    step 90 step_cost python3 scripts/device/step_cost_probe.py --platform CUDA --precision mixed \
        --sizes 1000 10000 1000000 --variants full stock_hertz --output "$OUT/step_cost_h100.json"
    if [ "${FINAL_SCALING:-1}" = 1 ]; then
        export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1  # the serial engine on one core
        step 70 scaling python3 scripts/bench_scaling.py --out "$OUT" --tag _h100 \
            --sizes 1000 10000 --engines CUDA:mixed serial --limits serial=10000 \
            --scenes demo --block-s 0.4
    fi
    scaling_1m_cuda 80
    batch_h100 60 20
    native_cuda 40
    validate_impact_cuda 30
    ;;
issues)
    tests_cuda 90
    step 60 step_cost_1m python3 scripts/device/step_cost_probe.py --platform CUDA --precision mixed \
        --sizes 1000000 --variants full stock_hertz --output "$OUT/step_cost_1m_h100.json"
    scaling_1m_cuda 80
    native_cuda 40
    validate_impact_cuda 30
    test_engine_cuda 50
    batch_h100 60 20
    ;;
short)
    step 45 step_cost_1m python3 scripts/device/step_cost_probe.py --platform CUDA --precision mixed \
        --sizes 1000000 --variants full --output "$OUT/step_cost_1m_h100.json"
    tests_cuda 100
    scaling_1m_cuda 80
    step 40 blocks python3 scripts/device/step_cost_probe.py --platform CUDA --precision mixed \
        --sizes 1000 --variants full stock_hertz --block-s 0.4 --blocks 1000 3000 \
        --output "$OUT/blocks_h100.json"
    step 45 step_cost_1m_shuffled python3 scripts/device/step_cost_probe.py --platform CUDA \
        --precision mixed --sizes 1000000 --variants full_shuffled \
        --output "$OUT/step_cost_1m_shuffled_h100.json"
    ;;
check)
    tests_cuda 140
    native_cuda_1m 110
    native_cuda 40
    test_engine_cuda 80
    step 40 test_batch_cuda env VIBRO_GPU_PLATFORM=CUDA python3 -m pytest -q -p no:cacheprovider \
        tests/test_batch.py -k gpu_kernels
    validate_impact_cuda 30
    ;;
cases)
    validate_cuda_double 150
    demo_cuda 100
    ;;
sort)
    tests_cuda 110
    step 80 sort_1m python3 scripts/device/sort_probe.py --platform CUDA --precision mixed \
        --media 1000000 --interval 4000 --output "$OUT/sort_1m_h100.json"
    ;;
sweep)
    step 200 kernel_sweep python3 scripts/device/kernel_sweep.py --platform CUDA --precision mixed \
        --sizes 1000000 10000 demo 1000 --block-s 0.3 --output "$OUT/kernel_sweep_h100.json" \
        --configs auto t1:VIBRO_DEM_THREADS_PER_PARTICLE=1 t2:VIBRO_DEM_THREADS_PER_PARTICLE=2 \
        t3:VIBRO_DEM_THREADS_PER_PARTICLE=3 t5:VIBRO_DEM_THREADS_PER_PARTICLE=5
    step 70 census_full_1m ncu --metrics gpu__time_duration.sum --csv \
        --log-file "$OUT/census_full_1m.csv" --launch-skip 1000 --launch-count 60 \
        python3 scripts/device/kernel_census.py --media 1000000 --variant full --steps 120
    for n in 1000000; do
        step 60 "ncu_pair_$n" ncu --set full -k regex:computeDEMContacts --launch-skip 40 \
            --launch-count 1 python3 scripts/device/kernel_census.py --media $n --variant full --steps 30
    done
    ;;
statistics)
    tests_cuda 110
    step 90 test_statistics_cuda python3 -m pytest -q -p no:cacheprovider \
        tests/test_surface_contacts.py tests/test_ramp.py tests/test_engine.py -k CUDA
    step 60 step_cost_events python3 scripts/device/step_cost_probe.py --platform CUDA \
        --precision mixed --sizes 10000 --variants full full_no_events --interleave 20 2000 \
        --output "$OUT/step_cost_events_cuda.json"
    # the rest of the call's 600 s (at least about 200 s where the steps above used their limits)
    step $((575 - SECONDS)) demo_converged python3 -m vibro_openmm.cli demo --platform CUDA \
        --until-converged --duration 300ms --progress jsonl --out /tmp/demo_conv
    demo_records
    tar czf "$PACK" -C "$OUT" .
    ;;
arcs)
    tests_cuda 130
    step 100 test_arcs_cuda python3 -m pytest -q -p no:cacheprovider tests/test_guard.py \
        tests/test_surface_contacts.py tests/test_ramp.py tests/test_engine.py -k "CUDA or cuda"
    step $((575 - SECONDS)) demo_converged python3 -m vibro_openmm.cli demo --platform CUDA \
        --progress jsonl --out /tmp/demo_conv
    demo_records
    tar czf "$PACK" -C "$OUT" .
    ;;
softening_small)
    step $((575 - SECONDS)) softening_small python3 scripts/bench_softening.py --platform CUDA \
        --jobs 5 --duration-ms 1200 --out "$OUT" --tag _small_cuda
    tar czf "$PACK" -C "$OUT" .
    ;;
softening_demo)
    tests_cuda 110
    test_engine_cuda 60
    step $((575 - SECONDS)) softening_demo python3 scripts/bench_softening.py --scene demo \
        --platform CUDA --jobs 2 --scales 1 0.1 --duration-ms 400 --settle-max-ms 300 \
        --out "$OUT" --tag _demo_cuda
    tar czf "$PACK" -C "$OUT" .
    ;;
all)
    tests_cuda 100
    native_cuda 50
    test_engine_cuda 60
    demo_cuda 90
    batch_h100 70 20
    validate_cuda_double 110
    native_cuda_1m 120
    ;;
*)
    echo "usage: bash scripts/device/h100_session.sh correct|speed|probe|records|final|issues|short|check|cases|sort|sweep|statistics|arcs|softening_small|softening_demo|all"; exit 2 ;;
esac

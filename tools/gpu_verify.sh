#!/usr/bin/env bash
# The GPU verification run of docs/gpu-verification.md, most important first (a lent machine's time is
# short): the CUDA tests (serially, so one process writes the per-stage error table), bench/fused.py at
# paper scale and the device-frame preview's A/B, the host-memory registration probe, the rest of the
# suite, then bench/fused.py at production scale.
# Usage (repository root, warp and the test wheels importable): bash tools/gpu_verify.sh OUT_DIR [STAGES]
# STAGES: some of "cuda paper host rest production" (all by default), so a lease too short for the whole
# run can take its parts in two calls.
set -u
out=${1:?usage: bash tools/gpu_verify.sh OUT_DIR [STAGES]}
stages=" ${2:-cuda paper host rest production} "
has() { [[ $stages == *" $1 "* ]]; }
mkdir -p "$out"
plans=$(mktemp -d)        # the exported plans: scratch, not sent back with OUT
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader | tee "$out/gpu.txt"
python3 -c "import warp, numpy, scipy; print('warp', warp.__version__, 'numpy', numpy.__version__, 'scipy', scipy.__version__)" | tee -a "$out/gpu.txt"
cuda_tests="tests/test_warp_backend.py tests/test_backend_dispatch.py tests/test_warp_bridge.py tests/test_fused.py tests/test_grid_preview.py tests/test_pipeline.py"
if has cuda; then
  WARPWAVE_STAGE_ERRORS="$out/stage_errors.json" timeout 300 python3 -m pytest -q -rs $cuda_tests > "$out/cuda_tests.txt" 2>&1
  echo "cuda tests rc=$?"; tail -4 "$out/cuda_tests.txt"
fi
if has paper; then
  timeout 60 python3 -m bench.fused --export "$plans" --only paper > "$out/export.txt" 2>&1
  timeout 90 python3 -m bench.fused --plans "$plans" --device cuda --only paper --frames 100000 --out "$out/paper" 2>&1 | tail -14
  timeout 90 python3 tools/probe_host_paths.py --plans "$plans" --only paper --preview-only --out "$out/preview_paths.json" \
    2>&1 | grep "preview device"
fi
if has host; then
  timeout 40 python3 tools/probe_host_register.py 1.0 > "$out/host_register.json" 2>&1; tail -2 "$out/host_register.json"
fi
if has rest; then
  ignore=$(for t in $cuda_tests; do printf -- "--ignore=%s " "$t"; done)
  xdist=$(python3 -c "import xdist" 2>/dev/null && echo "-n 12")
  timeout 200 python3 -m pytest -q -rs $xdist $ignore > "$out/rest_tests.txt" 2>&1
  echo "rest rc=$?"; tail -3 "$out/rest_tests.txt"
fi
has production && timeout 60 python3 -m bench.fused --export "$plans" --only production >> "$out/export.txt" 2>&1 && \
  timeout 60 python3 -m bench.fused --plans "$plans" --device cuda --only production --frames 20000 --host-frames 5000 --out "$out/production" 2>&1 | tail -14

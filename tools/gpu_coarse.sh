#!/usr/bin/env bash
# The GPU run of the coarse form (issue 14): kernel="coarse" (T = T0 + E + B (M - I) R E, two launches)
# against the default batch path, device-resident, alternating in one process, with its two kernels
# timed alone and the projection at three chunk sizes (tools/probe_coarse.py); bench/fused.py at
# production and paper scale (its batch rows include the coarse form; at production scale "auto" is it);
# the CUDA tests of the coarse form and the fused kernel, or of every CUDA test file.
# Usage (repository root, warp importable): bash tools/gpu_coarse.sh PLANS OUT_DIR STAGE...
#   STAGE: probe | production | paper | coarsetests | tests | alltests
set -u
plans=${1:?usage: bash tools/gpu_coarse.sh PLANS OUT_DIR STAGE...}
out=${2:?usage: bash tools/gpu_coarse.sh PLANS OUT_DIR STAGE...}
shift 2
mkdir -p "$out"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader | tee -a "$out/gpu.txt"
python3 -c "import warp; print('warp', warp.__version__)" | tee -a "$out/gpu.txt"
for stage in "$@"; do
  echo "== $stage $(date -u +%H:%M:%S)"
  case $stage in
    probe) timeout 190 python3 tools/probe_coarse.py "$plans" --rounds 2 --out "$out/coarse-probe.json" 2>&1 \
             | grep -v "^Module" | grep -v '"kind": "batch",' | tail -40
           python3 -c "import json,sys; [print(r['workload'], r['frames'], r['path'], r['round'], round(r['ms'],2), round(100*r['fraction_of_floor'],1)) for r in json.load(open(sys.argv[1])) if r['kind']=='batch']" "$out/coarse-probe.json" ;;
    production) timeout 200 python3 -m bench.fused --plans "$plans" --device cuda --only production --frames 20000 \
                  --host-frames 5000 --out "$out/production" 2>&1 | grep -v "^Module" | tail -45 ;;
    paper) timeout 220 python3 -m bench.fused --plans "$plans" --device cuda --only paper --frames 100000 \
             --out "$out/paper" 2>&1 | grep -v "^Module" | tail -45 ;;
    coarsetests) timeout 170 python3 -m pytest -q -p no:cacheprovider tests/test_coarse.py 2>&1 \
             | tail -12 | tee "$out/coarse-tests.txt" ;;
    tests) timeout 170 python3 -m pytest -q -p no:cacheprovider tests/test_coarse.py tests/test_fused.py 2>&1 \
             | tail -30 | tee "$out/tests.txt" ;;
    alltests) timeout 400 python3 -m pytest -q -p no:cacheprovider tests/test_coarse.py tests/test_fused.py \
                tests/test_warp_bridge.py tests/test_grid_preview.py tests/test_warp_backend.py \
                tests/test_backend_dispatch.py tests/test_butterfly.py tests/test_pipeline.py 2>&1 \
                | tail -45 | tee "$out/alltests.txt" ;;
  esac
done

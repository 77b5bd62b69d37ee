#!/usr/bin/env bash
# The GPU run of the fused kernel's table layouts (issue 14), most important first: the CUDA tests with
# kernel="auto" taking the fused kernel on CUDA (WARPWAVE_CUDA_AUTO=fused: every path, batch, preview,
# torch and host, then runs it), the same tests as shipped (auto: cuda_auto()'s default), then
# bench/fused.py at paper scale (the sliced-ELL and the CSR tables, the multi-launch kernels beside them).
# Usage (repository root, warp and the test wheels importable, plans exported by
#   python -m bench.fused --export PLANS --only paper): bash tools/gpu_fused.sh PLANS OUT_DIR
set -u
plans=${1:?usage: bash tools/gpu_fused.sh PLANS OUT_DIR}
out=${2:?usage: bash tools/gpu_fused.sh PLANS OUT_DIR}
mkdir -p "$out"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader | tee "$out/gpu.txt"
python3 -c "import warp, numpy, scipy; print('warp', warp.__version__, 'numpy', numpy.__version__, 'scipy', scipy.__version__)" | tee -a "$out/gpu.txt"
cuda_tests="tests/test_warp_backend.py tests/test_backend_dispatch.py tests/test_warp_bridge.py tests/test_fused.py tests/test_pipeline.py"
WARPWAVE_CUDA_AUTO=fused WARPWAVE_STAGE_ERRORS="$out/stage_errors_fused.json" timeout 240 python3 -m pytest -q -rs $cuda_tests -k "cuda or not cpu" > "$out/cuda_tests_auto_fused.txt" 2>&1
echo "cuda tests (auto=fused) rc=$?"; tail -3 "$out/cuda_tests_auto_fused.txt"
timeout 150 python3 -m bench.fused --plans "$plans" --device cuda --only paper --frames 100000 --out "$out/paper" 2>&1 | tail -40
WARPWAVE_STAGE_ERRORS="$out/stage_errors.json" timeout 150 python3 -m pytest -q -rs $cuda_tests -k "cuda or not cpu" > "$out/cuda_tests.txt" 2>&1
echo "cuda tests (auto as shipped) rc=$?"; tail -3 "$out/cuda_tests.txt"

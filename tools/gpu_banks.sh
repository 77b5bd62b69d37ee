#!/usr/bin/env bash
# The GPU run of the fused tables' entry order (issue 14): the batch with the entries ordered for the
# shared-memory banks against CSR order, alternating, at three block shapes; the production-scale
# multi-launch batch in L2-sized frame chunks; the CUDA tests with the bank order on; Nsight Compute's shared-load
# wavefronts and bank conflicts of both orders (where ncu is installed); bench/fused.py at paper scale.
# Usage (repository root, warp and the test wheels importable, plans exported by
#   python -m bench.fused --export PLANS): bash tools/gpu_banks.sh PLANS OUT_DIR
set -u
plans=${1:?usage: bash tools/gpu_banks.sh PLANS OUT_DIR}
out=${2:?usage: bash tools/gpu_banks.sh PLANS OUT_DIR}
mkdir -p "$out"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader | tee "$out/gpu.txt"
python3 -c "import warp; print('warp', warp.__version__)" | tee -a "$out/gpu.txt"
timeout 150 python3 tools/probe_fused_batch.py "$plans" --shapes 3x512 2x512 1x1024 --banks auto 0 --rounds 2 \
  | tee "$out/banks.jsonl"
timeout 90 python3 tools/probe_l2_chunks.py "$plans" --frames 2000 --chunks 0 32 16 8 | tee "$out/l2_chunks.jsonl"
cuda_tests="tests/test_warp_backend.py tests/test_fused.py tests/test_grid_preview.py tests/test_warp_bridge.py"
WARPWAVE_BANK_ORDER=on WARPWAVE_STAGE_ERRORS="$out/stage_errors.json" timeout 200 python3 -m pytest -q -rs $cuda_tests -k "cuda or not cpu" > "$out/cuda_tests.txt" 2>&1
echo "cuda tests rc=$?"; tail -3 "$out/cuda_tests.txt"
if command -v ncu > /dev/null; then
  for banks in 32 0; do
    timeout 60 ncu --metrics l1tex__data_bank_conflicts_pipe_lsu_mem_shared_op_ld.sum,l1tex__data_pipe_lsu_wavefronts_mem_shared_op_ld.sum,smsp__inst_executed_op_shared_ld.sum,gpu__time_duration.sum \
      -k regex:retarget_fused --launch-skip 2 --launch-count 1 \
      python3 tools/ncu_fused.py "$plans/plan-paper.npz" 3 512 slice 10000 $banks > "$out/ncu-banks$banks.txt" 2>&1
    grep -E "bank_conflicts|wavefronts|inst_executed|duration" "$out/ncu-banks$banks.txt"
  done
fi
WARPWAVE_BANK_ORDER=on timeout 120 python3 -m bench.fused --plans "$plans" --device cuda --only paper --frames 100000 --out "$out/paper" 2>&1 | tail -30

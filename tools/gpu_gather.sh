#!/usr/bin/env bash
# The GPU run of the fused kernel's C++ gathers (issue 14): the C++ gather ("native", the default)
# against the one over (index, weight) pairs ("packed") and Warp's gather ("slice"), alternating, at two
# block shapes (earlier runs of 2026-12-24 also timed a prefetching form and one over 16-bit indices and
# coded weights, "narrow"; both lost to native at 2 x 512 and were dropped: bench/RESULTS.md); the CUDA
# tests; Nsight Compute's stall reasons, L2 and DRAM bytes of the two C++ forms (where ncu is installed;
# NCU=0 skips it); both at 3 x 1024 (64 registers); bench/fused.py at paper scale.
# Usage (repository root, warp and the test wheels importable, plans exported by
#   python -m bench.fused --export PLANS): bash tools/gpu_gather.sh PLANS OUT_DIR   (NCU=0: no profile)
set -u
plans=${1:?usage: bash tools/gpu_gather.sh PLANS OUT_DIR}
out=${2:?usage: bash tools/gpu_gather.sh PLANS OUT_DIR}
mkdir -p "$out"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader | tee "$out/gpu.txt"
python3 -c "import warp; print('warp', warp.__version__)" | tee -a "$out/gpu.txt"
timeout 300 python3 tools/probe_fused_batch.py "$plans" --shapes 2x512 3x512 --layouts native packed slice --rounds 2 \
  | tee "$out/gather.jsonl"
if [ "${NCU:-1}" != 0 ] && command -v ncu > /dev/null; then
  # where the default shape's cycles go: stall reasons per issued instruction, L2 and DRAM bytes
  stalls=$(for r in long_scoreboard short_scoreboard barrier mio_throttle lg_throttle wait math_pipe_throttle \
      not_selected selected dispatch_stall no_instruction branch_resolving membar drain imc_miss tex_throttle misc; do
    printf 'smsp__average_warps_issue_stalled_%s_per_issue_active.ratio,' $r; done)
  for layout in native packed; do
    timeout 90 ncu --section LaunchStats --section WarpStateStats --section SchedulerStats --section SpeedOfLight \
      --metrics ${stalls}smsp__inst_executed.sum,gpu__time_duration.sum,l1tex__data_pipe_lsu_wavefronts_mem_shared_op_ld.sum,lts__t_bytes.sum,lts__t_sectors_srcunit_tex_op_read.sum,dram__bytes_read.sum,dram__bytes_write.sum,lts__throughput.avg.pct_of_peak_sustained_elapsed,l1tex__throughput.avg.pct_of_peak_sustained_elapsed \
      -k regex:retarget_fused --launch-skip 2 --launch-count 1 \
      python3 tools/ncu_fused.py "$plans/plan-paper.npz" 2 512 $layout 10000 > "$out/ncu-$layout.txt" 2>&1
    echo "ncu $layout"; grep -E "Registers Per|inst_executed|duration|wavefronts|Warp Cycles Per Issued|Eligible Warps|No Eligible|stalled|lts__|dram__|l1tex__t|Throughput" "$out/ncu-$layout.txt"
  done
fi
cuda_tests="tests/test_fused.py tests/test_warp_bridge.py tests/test_grid_preview.py"
WARPWAVE_STAGE_ERRORS="$out/stage_errors.json" timeout 200 python3 -m pytest -q -rs $cuda_tests \
  -k "cuda or not cpu" > "$out/cuda_tests.txt" 2>&1
echo "cuda tests rc=$?"; tail -3 "$out/cuda_tests.txt"
timeout 150 python3 -m bench.fused --plans "$plans" --device cuda --only paper --frames 100000 --out "$out/paper" 2>&1 | tail -30
timeout 120 python3 tools/probe_fused_batch.py "$plans" --shapes 3x1024 --layouts native packed --rounds 1 \
  --max-block-dim 3:1024 --label "3 frames up to 1024 threads (64 registers)" | tee -a "$out/gather.jsonl"

#!/usr/bin/env bash
# The GPU run of the lent preview results (issue 14): a new result of a host frame written by the grid
# kernel into a pinned buffer lent to the caller (PreviewGraphs.LEASE_MIN_BYTES) against the copy out of
# the one pinned result buffer, alternating in one process (tools/probe_host_paths.py --preview-only);
# then bench/fused.py at production scale (its preview rows take the default), the fused batch at one
# frame per block against the default shape, and bench/fused.py at paper scale. Exports the plans first
# where PLANS has none (needs the remesh extra: libigl, triangle).
# Usage (repository root, warp importable): bash tools/gpu_leases.sh PLANS OUT_DIR
set -u
plans=${1:?usage: bash tools/gpu_leases.sh PLANS OUT_DIR}
out=${2:?usage: bash tools/gpu_leases.sh PLANS OUT_DIR}
mkdir -p "$out" "$plans"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader | tee "$out/gpu.txt"
python3 -c "import warp; print('warp', warp.__version__)" | tee -a "$out/gpu.txt"
[ -f "$plans/plan-production.npz" ] || timeout 120 python3 -m bench.fused --export "$plans" 2>&1 | tail -2
timeout 240 python3 tools/probe_host_paths.py --plans "$plans" --preview-only --forms grid --calls 600 \
  --out "$out/leases.json" 2>&1 | grep -v "^Module" | tail -30
timeout 240 python3 -m bench.fused --plans "$plans" --device cuda --only production --frames 20000 \
  --host-frames 5000 --out "$out/production" 2>&1 | grep -v "^Module" | tail -40
# the fused batch at one frame per block (two or three blocks an SM) beside the default 2 x 512
timeout 120 python3 tools/probe_fused_batch.py "$plans" --shapes 2x512 1x512 1x256 --layouts packed --rounds 2 \
  | tee "$out/shapes.jsonl"
timeout 200 python3 -m bench.fused --plans "$plans" --device cuda --only paper --frames 100000 \
  --out "$out/paper" 2>&1 | grep -v "^Module" | tail -30

#!/usr/bin/env bash
# One part of a GPU session on the lent device machine, after Warp is staged (../shared/gpu/README.md) and this
# checkout is installed there. Logs and JSON lines go to $OUT; each part ends with a short table.
#   tests   the whole suite with cuda:0 (plus cpu where the staged Warp has its CPU compiler), the graph-fault
#           repro under compute-sanitizer
#   decode  NVDEC against OpenCV (phone-walk and a 1080p H.264 clip encoded on the device), its tests, and the
#           end-to-end stream benchmark (relvis run against decode-only, same file, same run)
#   bench   fused pass / maps, boost / rotate4d, FAST against 16-thread OpenCV, relvis bench
set -uo pipefail
part="$1"
OUT="${OUT:-/tmp/relvis-out}"
mkdir -p "$OUT"
export PYTHONUNBUFFERED=1
DATA="${DATA:-.gpu/data}"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader > "$OUT/card-$part.txt"
git rev-parse --short HEAD >> "$OUT/card-$part.txt" 2>/dev/null
case "$part" in
tests)
  timeout "${TEST_TIMEOUT:-420}" python3 -m pytest tests -q -p no:cacheprovider -ra -x --maxfail=30 \
    > "$OUT/tests.txt" 2>&1
  grep -E "^(FAILED|ERROR)" "$OUT/tests.txt" | head -30; tail -n 3 "$OUT/tests.txt"
  timeout 120 compute-sanitizer --tool memcheck --print-limit 3 python3 benchmarks/gpu/graph_fault_repro.py \
    > "$OUT/repro-kept.txt" 2>&1; tail -n 2 "$OUT/repro-kept.txt"
  timeout 120 compute-sanitizer --tool memcheck --print-limit 3 python3 benchmarks/gpu/graph_fault_repro.py --drop \
    > "$OUT/repro-drop.txt" 2>&1; grep -m3 -E "Invalid|illegal|ERROR SUMMARY" "$OUT/repro-drop.txt"
  ;;
decode)
  timeout 300 python3 benchmarks/gpu/nvdec_check.py "$DATA/video.mp4" --make-h264 /tmp/synth.h264 \
    --make-mp4 /tmp/synth.mp4 --json "$OUT/nvdec.jsonl" > "$OUT/nvdec.txt" 2>&1; tail -n 30 "$OUT/nvdec.txt"
  RELVIS_TEST_DEVICES=cuda:0 RELVIS_PHONE_VIDEO="$DATA/video.mp4" timeout 120 python3 -m pytest tests/test_nvdec.py \
    -q -p no:cacheprovider -rs > "$OUT/nvdec-tests.txt" 2>&1; tail -n 4 "$OUT/nvdec-tests.txt"
  v=("$DATA/video.mp4"); [ -f /tmp/synth.mp4 ] && v+=(/tmp/synth.mp4)
  for f in "" fast; do
    timeout 240 python3 benchmarks/stream_e2e.py "${v[@]}" --device cuda:0 --backend opencv nvdec --repeats 3 \
      --features "$f" --host-api 1080x1920x3 --json "$OUT/e2e.jsonl" 2>&1 | tail -n 6
  done
  ;;
bench)
  timeout 200 python3 benchmarks/gpu/fused_check.py --json "$OUT/fused.jsonl" > "$OUT/fused.txt" 2>&1
  tail -n 25 "$OUT/fused.txt"
  timeout 90 python3 benchmarks/gpu/boost_check.py > "$OUT/boost.txt" 2>&1; tail -n 8 "$OUT/boost.txt"
  timeout 60 python3 benchmarks/gpu/fast_check.py --json "$OUT/fast.jsonl" 2>&1 | tail -n 2
  timeout 200 relvis bench --device cuda:0 --sizes 1080p,4K,16M --json "$OUT/bench.jsonl" > "$OUT/bench.txt" 2>&1
  tail -n 40 "$OUT/bench.txt"
  ;;
esac

#!/usr/bin/env bash
# One part of a GPU session on the lent device machine, after Warp is staged (../shared/gpu/README.md) and this
# checkout is installed there. Logs and JSON lines go to $OUT; each part ends with a short table.
#   core    the tests of the CUDA paths that changed most (cuda:0; cpu cases skip where the staged Warp has no CPU
#           compiler), a quick fused-pass check, the graph-fault repro under compute-sanitizer
#   rest    every other test file on cuda:0
#   decode  NVDEC against OpenCV (phone-walk and a 1080p H.264 clip encoded on the device), its tests, and the
#           end-to-end stream benchmark (relvis run against decode-only, same file, same run)
#   bench   fused pass / maps, boost / rotate4d, FAST against 16-thread OpenCV
#   relvisbench  relvis bench at 1080p, 4K and 16M
set -uo pipefail
part="$1"
OUT="${OUT:-/tmp/relvis-out}"
mkdir -p "$OUT"
export PYTHONUNBUFFERED=1
DATA="${DATA:-.gpu/data}"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader > "$OUT/card-$part.txt"
git rev-parse --short HEAD >> "$OUT/card-$part.txt" 2>/dev/null
FIRST="tests/test_stream.py tests/test_frame_pass.py tests/test_frames.py tests/test_pipeline.py tests/test_corners.py
  tests/test_nvdec.py tests/test_mask.py tests/test_schlingel.py tests/test_lorentz.py tests/test_rotation.py"
export RELVIS_TEST_DEVICES="${RELVIS_TEST_DEVICES:-cuda:0}"
case "$part" in
core)  # the tests of what changed most on CUDA, a quick fused-pass check, the graph-fault cause
  # shellcheck disable=SC2086
  timeout "${TEST_TIMEOUT:-300}" python3 -m pytest $FIRST -q -p no:cacheprovider -ra --maxfail=30 \
    > "$OUT/tests-core.txt" 2>&1
  grep -E "^(FAILED|ERROR)" "$OUT/tests-core.txt" | head -30; tail -n 2 "$OUT/tests-core.txt"
  timeout 150 python3 benchmarks/gpu/fused_check.py --quick --json "$OUT/fused-quick.jsonl" > "$OUT/fused-quick.txt" 2>&1
  tail -n 14 "$OUT/fused-quick.txt"
  timeout 90 compute-sanitizer --tool memcheck --print-limit 3 python3 benchmarks/gpu/graph_fault_repro.py --drop \
    > "$OUT/repro-drop.txt" 2>&1; grep -m3 -E "Invalid|illegal|ERROR SUMMARY|replayed" "$OUT/repro-drop.txt"
  ;;
rest)  # every other test file
  # shellcheck disable=SC2086
  others=$(ls tests/test_*.py | grep -v -F -x -f <(tr ' ' '\n' <<< "$FIRST" | sed '/^$/d'))
  # shellcheck disable=SC2086
  timeout "${TEST_TIMEOUT:-400}" python3 -m pytest $others -q -p no:cacheprovider -ra --maxfail=30 \
    > "$OUT/tests-rest.txt" 2>&1
  grep -E "^(FAILED|ERROR)" "$OUT/tests-rest.txt" | head -30; tail -n 2 "$OUT/tests-rest.txt"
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
  timeout 330 python3 benchmarks/gpu/fused_check.py --json "$OUT/fused.jsonl" > "$OUT/fused.txt" 2>&1
  tail -n 30 "$OUT/fused.txt"
  timeout 90 python3 benchmarks/gpu/boost_check.py > "$OUT/boost.txt" 2>&1; tail -n 8 "$OUT/boost.txt"
  timeout 60 python3 benchmarks/gpu/fast_check.py --json "$OUT/fast.jsonl" 2>&1 | tail -n 2
  ;;
relvisbench)
  timeout 300 relvis bench --device cuda:0 --sizes 1080p,4K,16M --json "$OUT/bench.jsonl" > "$OUT/bench.txt" 2>&1
  tail -n 45 "$OUT/bench.txt"
  ;;
esac

#!/usr/bin/env bash
# Everything of a GPU session in one call, most important first, for a session with little device time left:
# the CUDA tests of the stage, the fused pass and the pipeline; the fused-pass check; end to end (OpenCV and NVDEC
# feeding the stage); NVDEC against OpenCV; FAST against 16-thread OpenCV; boost. Each step's log is under $OUT.
set -uo pipefail
OUT="${OUT:-/tmp/relvis-out}"; mkdir -p "$OUT"; export PYTHONUNBUFFERED=1 RELVIS_TEST_DEVICES=cuda:0
DATA="${DATA:-.gpu/data}"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader | tee "$OUT/card.txt"
timeout "${T_TESTS:-170}" python3 -m pytest tests/test_stream.py tests/test_frame_pass.py tests/test_pipeline.py \
  tests/test_frames.py tests/test_corners.py tests/test_mask.py tests/test_schlingel.py tests/test_swar.py \
  tests/test_histograms.py tests/test_lorentz.py -q -p no:cacheprovider -ra \
  --maxfail=25 > "$OUT/tests.txt" 2>&1
grep -E "^(FAILED|ERROR)" "$OUT/tests.txt" | cut -c1-160 | head -25; tail -n 1 "$OUT/tests.txt"
timeout 90 python3 benchmarks/gpu/fused_check.py --quick --rounds 3 --reps 100 --json "$OUT/fused.jsonl" \
  > "$OUT/fused.txt" 2>&1; tail -n 14 "$OUT/fused.txt"
timeout 80 python3 benchmarks/stream_e2e.py "$DATA/video.mp4" --device cuda:0 --backend opencv nvdec --repeats 1 \
  --host-api 1080x1920x3 --json "$OUT/e2e.jsonl" > "$OUT/e2e.txt" 2>&1; tail -n 6 "$OUT/e2e.txt"
timeout 60 python3 benchmarks/gpu/fast_check.py --json "$OUT/fast.jsonl" > "$OUT/fast.txt" 2>&1; tail -n 2 "$OUT/fast.txt"
timeout 60 python3 benchmarks/gpu/boost_check.py --repeats 7 > "$OUT/boost.txt" 2>&1; tail -n 8 "$OUT/boost.txt"
timeout 80 python3 benchmarks/gpu/nvdec_check.py "$DATA/video.mp4" --skip-variants --repeat 1 \
  --json "$OUT/nvdec.jsonl" > "$OUT/nvdec.txt" 2>&1; tail -n 12 "$OUT/nvdec.txt"

#!/usr/bin/env bash
# The main job's contract across seeds and thread counts: README command 1's
# training (configs/demo/lmscnet-ss_prior_demo.py) and its baseline
# (lmscnet-ss_baseline_demo.py), seeds 0-2, with 2 threads (one run at a
# time, the whole machine) and with 1 thread (two runs at a time, one core
# each: what a slower machine's single core sees). Every run's wall time and
# final val IoU / mIoU go to OUT/table.tsv; the first run starts from an
# empty directory, so its wall time includes generating the demo data.
#
#   bash benchmarks/main_job_table.sh [OUT]      # default work_dirs/main_job_table
#   python benchmarks/main_job_table.py OUT      # the Markdown table
set -euo pipefail
REPO="$(cd "$(dirname "$0")/.." && pwd)"
OUT="$(realpath -m "${1:-work_dirs/main_job_table}")"
SEEDS="${SEEDS:-0 1 2}"
mkdir -p "$OUT/fresh"
TABLE="$OUT/table.tsv"
[ -f "$TABLE" ] || printf 'variant\tseed\tthreads\twall_s\tlog\n' > "$TABLE"

run() {  # variant seed threads
  local variant=$1 seed=$2 threads=$3
  local cfg="$REPO/configs/demo/lmscnet-ss_${variant}_demo.py"
  local wd="$OUT/${variant}_seed${seed}_t${threads}"
  if grep -q "^${variant}	${seed}	${threads}	" "$TABLE"; then return; fi
  local t0 t1
  t0=$(date +%s.%N)
  # from $OUT/fresh: data/sscp_demo is generated there by the first run
  (cd "$OUT/fresh" && OMP_NUM_THREADS=$threads NUMBA_NUM_THREADS=$threads \
    python "$REPO/tools/train.py" "$cfg" --work-dir "$wd" \
    --cfg-options "randomness.seed=$seed" > "$wd.out" 2>&1)
  t1=$(date +%s.%N)
  printf '%s\t%s\t%s\t%s\t%s\n' "$variant" "$seed" "$threads" \
    "$(awk "BEGIN { printf \"%.1f\", $t1 - $t0 }")" "$wd.out" >> "$TABLE"
}

for seed in $SEEDS; do          # 2 threads: one run at a time
  run prior "$seed" 2
  run baseline "$seed" 2
done
for seed in $SEEDS; do          # 1 thread: the pair side by side
  run prior "$seed" 1 &
  run baseline "$seed" 1 &
  wait
done
python "$REPO/benchmarks/main_job_table.py" "$OUT"

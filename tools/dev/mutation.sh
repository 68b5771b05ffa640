#!/usr/bin/env bash
# Mutation testing (cosmic-ray) of the modules where a silent error costs a
# paper's numbers: each module is mutated one change at a time in a scratch
# copy of the tree (HEAD), its test files run (-x), and every mutant that no
# test kills is reported. docs/testing.md lists the equivalent survivors.
#
#   pip install -e ".[dev]"                  # cosmic-ray
#   bash tools/dev/mutation.sh               # every module below
#   bash tools/dev/mutation.sh prior_states ssc_metric
#   MUTATION_OUT=DIR bash tools/dev/mutation.sh ...   # default work_dirs/mutation
#
# Per module: OUT/<key>.sqlite (the session; rerunning resumes it),
# OUT/<key>.txt (cr-report: every mutant and its outcome) and one summary line
# in OUT/summary.tsv (mutants, killed, survived, incompetent, timeouts).
# cosmic-ray (not mutmut 3): it edits the file on disk and runs the tests as
# they are, so numba kernels are mutated and recompiled like any code; mutmut
# 3's trampolines cannot be compiled by numba.
set -euo pipefail
REPO="$(cd "$(dirname "$0")/../.." && pwd)"
OUT="$(realpath -m "${MUTATION_OUT:-$REPO/work_dirs/mutation}")"
TIMEOUT="${MUTATION_TIMEOUT:-300}"

declare -A MODULE TESTS
MODULE[raycast]=sscp_plugin/ops/raycast.py
TESTS[raycast]="tests/test_ops/test_raycast.py tests/test_ops/test_raycast_slab.py tests/test_ops/test_properties.py"
MODULE[voxel_vote]=sscp_plugin/ops/voxel_vote.py
TESTS[voxel_vote]="tests/test_ops/test_voxel_vote.py tests/test_ops/test_properties.py"
MODULE[prior_states]=sscp_plugin/core/prior_states.py
TESTS[prior_states]="tests/test_core/test_prior_states.py tests/test_datasets/test_transforms/test_priors.py"
MODULE[ssc_metric]=sscp_plugin/evaluation/ssc_metric.py
TESTS[ssc_metric]="tests/test_evaluation/test_ssc_metric.py"
MODULE[loading]=sscp_plugin/datasets/transforms/loading.py
TESTS[loading]="tests/test_datasets/test_transforms tests/test_datasets/test_semantickitti_ssc.py"
MODULE[ssc_labels]=sscp_plugin/ssc_labels/kernels.py
TESTS[ssc_labels]="tests/test_ssc_labels"
KEYS=(raycast voxel_vote prior_states ssc_metric loading ssc_labels)

command -v cosmic-ray >/dev/null || {
  echo "cosmic-ray not found: pip install -e \".[dev]\"" >&2; exit 2; }
[ $# -gt 0 ] && KEYS=("$@")
mkdir -p "$OUT"
SUMMARY="$OUT/summary.tsv"
[ -f "$SUMMARY" ] || printf 'module\tfile\tmutants\tkilled\tsurvived\tincompetent\ttimeout\tscore\n' > "$SUMMARY"

for key in "${KEYS[@]}"; do
  module="${MODULE[$key]:-}"
  [ -n "$module" ] || { echo "unknown module key $key (${!MODULE[*]})" >&2; exit 2; }
  work="$OUT/tree_$key"   # scratch copy of HEAD: cosmic-ray edits files in place
  if [ ! -d "$work" ]; then
    mkdir -p "$work" && git -C "$REPO" archive HEAD | tar -x -C "$work"
  fi
  # a run killed mid-mutant leaves that mutant applied: start from HEAD's file
  git -C "$REPO" show "HEAD:$module" > "$work/$module"
  cfg="$OUT/$key.toml"
  cat > "$cfg" <<TOML
[cosmic-ray]
module-path = "$module"
timeout = $TIMEOUT
excluded-modules = []
test-command = "env PYTHONPATH=$work NUMBA_CACHE_DIR=$work/.numba_cache python -m pytest -x -q -p no:cacheprovider ${TESTS[$key]}"

[cosmic-ray.distributor]
name = "local"
TOML
  db="$OUT/$key.sqlite"
  (
    cd "$work"
    [ -f "$db" ] || cosmic-ray init "$cfg" "$db"
    echo "== $key: $module; baseline (the tests pass unmutated)"
    cosmic-ray baseline "$cfg"
    cosmic-ray exec "$cfg" "$db"
  )
  cr-report --show-diff --show-pending "$db" > "$OUT/$key.txt"
  python "$REPO/tools/dev/mutation_summary.py" "$db" "$key" "$module" >> "$SUMMARY"
  tail -1 "$SUMMARY"
done
column -t -s $'\t' "$SUMMARY"

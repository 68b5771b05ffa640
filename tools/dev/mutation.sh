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
#   MUTATION_OPERATORS=all ...   # every cosmic-ray operator (default: selective)
#   MUTATION_SAMPLE=all ...      # no sampling (default: SAMPLE[key] below)
#   bash tools/dev/mutation.sh --survivors KEY ...   # rerun last run's survivors
#
# Selective operators (the default): of cosmic-ray's replacements of a binary
# operator (11 each) only the nearest one is run (+ -> -, * -> /, // -> /, ...)
# and of a comparison (up to 9) the boundary shift and the negation (< -> <=,
# < -> >=, == -> !=, is -> is not, in -> not in); every other operator runs in
# full. The rest are filtered (cr-filter-operators: "skipped", not counted).
# Sampling: a module with a SAMPLE size runs a seeded random sample of that
# many selective mutants (the others "not in the sample"); the summary gives
# the score's 95 % interval. The sample is drawn once, when a session starts.
# --survivors KEY: the tree is refreshed from HEAD (new tests; the module
# itself stays the one the session mutated, OUT/KEY.commit), OUT/KEY.sqlite
# (or the last rerun, OUT/KEY.after.sqlite) is copied to OUT/KEY.after.sqlite
# with its survivors made pending again and only they run: killed before
# stays killed (tests were only added), so the after-score is the
# before-kills plus the survivors the new tests kill.
#
# Per module: OUT/<key>.sqlite (the session; rerunning resumes it),
# OUT/<key>.txt (cr-report: every mutant and its outcome) and one summary line
# in OUT/summary.tsv (tools/dev/mutation_summary.py: mutants, selective,
# tested, killed, survived, incompetent, timeouts, score, 95 % interval).
# cosmic-ray (not mutmut 3): it edits the file on disk and runs the tests as
# they are, so numba kernels are mutated and recompiled like any code; mutmut
# 3's trampolines cannot be compiled by numba.
set -euo pipefail
REPO="$(cd "$(dirname "$0")/../.." && pwd)"
OUT="$(realpath -m "${MUTATION_OUT:-$REPO/work_dirs/mutation}")"
OPERATORS="${MUTATION_OPERATORS:-selective}"
SURVIVORS=0
if [ "${1:-}" = "--survivors" ]; then SURVIVORS=1; shift; fi

declare -A MODULE TESTS TIMEOUTS
# per-module timeout: ~3x an unmutated run here (a mutant that loops forever
# is a timeout, counted as killed)
TIMEOUTS=([raycast]=240 [voxel_vote]=150 [prior_states]=120 [ssc_metric]=90
          [loading]=300 [ssc_labels]=120)
# sample sizes that keep a module under ~45 min beside a second module on 2
# cores (2026-12-18: raycast's 60 in 40 min, ssc_labels ~1 a minute); the
# others run every selective mutant
declare -A SAMPLE=([raycast]=60 [voxel_vote]=60 [ssc_labels]=40)
SAMPLE_SEED=0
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
case "$OPERATORS" in selective|all) ;; *)
  echo "MUTATION_OPERATORS must be selective or all, not $OPERATORS" >&2; exit 2;;
esac
mkdir -p "$OUT"
SUMMARY="$OUT/summary.tsv"
[ -f "$SUMMARY" ] || printf 'module\tfile\tmutants\tselective\ttested\tkilled\tsurvived\tincompetent\ttimeout\tscore\tinterval\n' > "$SUMMARY"

for key in "${KEYS[@]}"; do
  module="${MODULE[$key]:-}"
  [ -n "$module" ] || { echo "unknown module key $key (${!MODULE[*]})" >&2; exit 2; }
  work="$OUT/tree_$key"   # scratch copy of HEAD: cosmic-ray edits files in place
  [ "$SURVIVORS" = 1 ] && rm -rf "$work"   # the new tests
  if [ ! -d "$work" ]; then
    mkdir -p "$work" && git -C "$REPO" archive HEAD | tar -x -C "$work"
  fi
  # the module as the session found it (mutants are positions in that file;
  # a run killed mid-mutant leaves one applied): the commit recorded when the
  # session started, HEAD for a new one
  db="$OUT/$key.sqlite"
  commit="$(git -C "$REPO" rev-parse HEAD)"
  [ -f "$db" ] && [ -f "$OUT/$key.commit" ] && commit="$(cat "$OUT/$key.commit")"
  git -C "$REPO" show "$commit:$module" > "$work/$module"
  cfg="$OUT/$key.toml"
  cat > "$cfg" <<TOML
[cosmic-ray]
module-path = "$module"
timeout = ${MUTATION_TIMEOUT:-${TIMEOUTS[$key]}}
excluded-modules = []
test-command = "env PYTHONPATH=$work NUMBA_CACHE_DIR=$work/.numba_cache python -m pytest -x -q -p no:cacheprovider ${TESTS[$key]}"

[cosmic-ray.distributor]
name = "local"
TOML
  if [ "$OPERATORS" = selective ]; then
    # exclude (regexes matched at the start of the operator's name) all but
    # the nearest binary replacement and the boundary / negation comparisons
    cat >> "$cfg" <<'TOML'

[cosmic-ray.filters.operators-filter]
exclude-operators = [
  "core/ReplaceBinaryOperator_(?!(Add_Sub|Sub_Add|Mul_Div|Div_Mul|FloorDiv_Div|Mod_FloorDiv|Pow_Mul|MatMult_Mul|BitAnd_BitOr|BitOr_BitAnd|BitXor_BitOr|LShift_RShift|RShift_LShift)$)",
  "core/ReplaceComparisonOperator_(?!(Lt_LtE|Lt_GtE|LtE_Lt|LtE_Gt|Gt_GtE|Gt_LtE|GtE_Gt|GtE_Lt|Eq_NotEq|NotEq_Eq|Is_IsNot|IsNot_Is|In_NotIn|NotIn_In)$)",
]
TOML
  fi
  if [ "$SURVIVORS" = 1 ]; then
    [ -f "$db" ] || { echo "no $db to take the survivors from" >&2; exit 2; }
    src="$db"   # the survivors of the latest run: a rerun's if there is one
    [ -f "$OUT/$key.after.sqlite" ] && src="$OUT/$key.after.sqlite"
    python "$REPO/tools/dev/mutation_summary.py" --reopen-survivors "$src" \
      "$OUT/$key.after.sqlite"
    db="$OUT/$key.after.sqlite"
  fi
  (
    cd "$work"
    fresh=0
    if [ ! -f "$db" ]; then
      cosmic-ray init "$cfg" "$db"; fresh=1
      echo "$commit" > "$OUT/$key.commit"
    fi
    [ "$(cosmic-ray dump "$db" | head -c 1)" ] || {
      echo "$db holds no mutants of $module: delete it and rerun" >&2; exit 2; }
    # pending mutants only: a resumed or reopened session keeps its results
    if [ "$OPERATORS" = selective ]; then cr-filter-operators "$db" "$cfg"; fi
    size="${MUTATION_SAMPLE:-${SAMPLE[$key]:-all}}"
    if [ "$fresh" = 1 ] && [ "$size" != all ]; then
      python "$REPO/tools/dev/mutation_summary.py" --sample "$size" \
        "$SAMPLE_SEED" "$db"
    fi
    echo "== $key: $module; baseline (the tests pass unmutated)"
    cosmic-ray baseline "$cfg"
    cosmic-ray exec "$cfg" "$db"
  )
  report="$OUT/$key.txt"; label="$key"
  [ "$SURVIVORS" = 1 ] && { report="$OUT/$key.after.txt"; label="$key (after)"; }
  cr-report --show-diff --show-pending "$db" > "$report"
  python "$REPO/tools/dev/mutation_summary.py" "$db" "$label" "$module" >> "$SUMMARY"
  tail -1 "$SUMMARY"
done
column -t -s $'\t' "$SUMMARY"

#!/usr/bin/env bash
# One-shot GPU check (benchmarks/gpu_check.py) on a machine without network:
# installs the wheels carried in WHEEL_DIR (no index, nothing downloaded),
# then runs the check under an 8-minute cap and writes gpu_check.md to $OUT
# (or the current directory).
#
#   bash benchmarks/gpu_check_wheels.sh .whl      # here, with network
#   bash benchmarks/gpu_check.sh .whl             # there
#
# The GPU machine is expected to hold torch (CUDA build), numpy, numba,
# opencv, matplotlib, pyyaml and rich already; the wheels add mmengine,
# mmcv-lite and their small pure-Python needs (and spconv when carried).
set -uo pipefail
REPO="$(cd "$(dirname "$0")/.." && pwd)"
WHEELS="${1:-$REPO/.whl}"
if ls "$WHEELS"/*.whl >/dev/null 2>&1; then
  python3 -m pip install -q --no-index --no-deps --no-compile \
    --no-cache-dir --upgrade --target /tmp/sscp_site "$WHEELS"/*.whl || exit 1
  export PYTHONPATH=/tmp/sscp_site
fi
export PYTHONPATH="$REPO${PYTHONPATH:+:$PYTHONPATH}"
export PYTHONUNBUFFERED=1
cd "$REPO"
timeout 480 python3 benchmarks/gpu_check.py --out "${OUT:-.}/gpu_check.md"

#!/usr/bin/env bash
# Download (here, where PyPI is reachable) the wheels benchmarks/gpu_check.sh
# installs on a GPU machine without network: mmengine, mmcv-lite and their
# pure-Python needs for CPython $PYVER (default 3.12, the GPU image's).
# WITH_SPCONV=1 adds spconv-cu126 and cumm (about 98 MB together: over the
# device tool's 64 MiB per call, so only for a machine reached otherwise);
# without them the SSA-SC / JS3C-Net rows say "spconv not installed".
#
#   bash benchmarks/gpu_check_wheels.sh .whl
set -euo pipefail
DEST="${1:-.whl}"
PYVER="${PYVER:-3.12}"
PKGS=(mmengine==0.10.7 mmcv-lite==2.2.0 addict termcolor yapf==0.43.0)
if [ "${WITH_SPCONV:-0}" = 1 ]; then
  PKGS+=(spconv-cu126 cumm-cu126 pccm ccimport fire)
fi
mkdir -p "$DEST"
python3 -m pip download -q --no-deps --only-binary=:all: \
  --python-version "$PYVER" --implementation cp \
  --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 \
  --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 \
  -d "$DEST" "${PKGS[@]}"
du -sh "$DEST"

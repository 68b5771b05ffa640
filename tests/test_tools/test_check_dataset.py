import os.path as osp
import sys

import numpy as np

from sscp_plugin.datasets.check import check_dataset, format_report
from sscp_plugin.fileio import write_scan, write_voxel_mask
from tests.helpers.tool_server import run_script
from tests.test_datasets.test_semantickitti_ssc import make_tree

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
TOOL = osp.join(REPO, 'tools', 'check_dataset.py')


def run_tool(*args):
    return run_script([sys.executable, TOOL, *args, '--no-progress'],
                      capture_output=True,
                      text=True,
                      timeout=300)


def test_real_sample_reports_offset_plus_one(real_root):
    res = run_tool(real_root, '--sequences', '00')
    assert res.returncode == 0, res.stderr
    assert 'Detected voxel z_offset: +1' in res.stdout
    row = [ln for ln in res.stdout.splitlines() if ln.startswith('| custom')]
    cells = [c.strip() for c in row[0].strip('|').split('|')]
    iou0, iou1 = float(cells[-3]), float(cells[-2])
    assert iou1 > 0.99 and iou0 < 0.5


def test_offset_zero_on_shift_free_tree(tmp_path):
    """A tree whose .bin is the scan voxelized without shift -> 0."""
    from sscp_plugin.core.grid import SEMANTIC_KITTI_GRID
    d = tmp_path / 'sequences' / '08'
    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(0, 51, (3000, 2)) - [0, 25],
                rng.uniform(-2, 4.3, 3000),
                np.zeros(3000)].astype(np.float32)
    write_scan(str(d / 'velodyne' / '000000.bin'), pts)
    write_voxel_mask(
        str(d / 'voxels' / '000000.bin'), SEMANTIC_KITTI_GRID.voxelize(pts))
    reports = check_dataset(str(tmp_path), splits=['val'], progress=False)
    assert reports['val'][0].z_offset == 0
    assert 'Detected voxel z_offset: +0' in format_report(reports)


def test_errors_give_nonzero_exit(tmp_path):
    root = make_tree(str(tmp_path), seqs=('08', ))
    seq = osp.join(root, 'sequences', '08')
    with open(osp.join(seq, 'voxels', '000005.invalid'), 'r+b') as f:
        f.truncate(1000)  # wrong size
    with open(osp.join(seq, 'velodyne', '000000.bin'), 'ab') as f:
        f.write(b'\0' * 3)  # not a multiple of 16
    res = run_tool(root, '--split', 'val')
    assert res.returncode == 1
    # the reader's own wording (fileio owns the size rules)
    assert ('000005.invalid: packed voxel file has 1000 bytes, expected '
            '262144') in res.stdout
    assert '000000.bin' in res.stdout and 'multiple of 16' in res.stdout


def test_unknown_label_ids_are_errors(tmp_path):
    root = make_tree(str(tmp_path), seqs=('08', ), frames=('000000', ))
    lab = np.zeros((256, 256, 32), np.uint16)
    lab[0, 0, 0] = 7  # no such raw id
    from sscp_plugin.fileio import write_voxel_labels
    write_voxel_labels(osp.join(root, 'sequences/08/voxels/000000.label'), lab)
    reports = check_dataset(root, splits=['val'], progress=False)
    errs = reports['val'][0].errors
    assert any('000000.label' in e and '[7]' in e for e in errs)


def test_missing_root(tmp_path):
    res = run_tool(str(tmp_path / 'none'))
    assert res.returncode == 2 and 'not a SemanticKITTI tree' in res.stderr

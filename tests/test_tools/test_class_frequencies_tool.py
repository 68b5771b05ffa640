"""tools/class_frequencies.py and count_ssc_classes on a hand-made tree:
two frames whose voxel labels and .invalid masks are written here, so the
expected counts are known without running the code under test."""
import json
import os.path as osp

import numpy as np
import pytest

from sscp_plugin.core.grid import SEMANTIC_KITTI_GRID
from sscp_plugin.fileio import write_voxel_labels, write_voxel_mask
from tests.helpers.toy_plugin import load_tool

DIMS = SEMANTIC_KITTI_GRID.dims
N = int(np.prod(DIMS))


def _write_tree(root):
    """Frame 0: 100 car (raw 10), 50 road (raw 40), 7 outlier (raw 1 -> 255),
    30 car voxels marked invalid; frame 1: 20 pole (raw 80). The rest is
    empty (raw 0)."""
    vox = osp.join(root, 'sequences', '00', 'voxels')
    frames = []
    lab = np.zeros(N, np.uint16)
    lab[:130] = 10
    lab[130:180] = 40
    lab[180:187] = 1
    inv = np.zeros(N, bool)
    inv[100:130] = True
    frames.append((lab, inv))
    lab = np.zeros(N, np.uint16)
    lab[:20] = 80
    frames.append((lab, np.zeros(N, bool)))
    for i, (lab, inv) in enumerate(frames):
        stem = osp.join(vox, f'{i:06d}')
        write_voxel_labels(stem + '.label', lab.reshape(DIMS))
        write_voxel_mask(stem + '.invalid', inv.reshape(DIMS))
        write_voxel_mask(stem + '.bin', np.zeros(DIMS, bool))
    expected = np.zeros(20, np.int64)
    expected[1] = 100  # car outside the invalid voxels
    expected[9] = 50  # road
    expected[18] = 20  # pole
    expected[0] = (N - 187) + (N - 20)  # the rest: empty (raw 0)
    return expected


CFG = '''
default_scope = 'sscp'
custom_imports = dict(imports=['sscp_plugin'], allow_failed_imports=False)
train_dataloader = dict(dataset=dict(
    type='SemanticKittiSSCDataset', data_root={root!r}, sequences=['00'],
    z_offset=0, pipeline=[dict(type='LoadSSCTarget')]))
'''


@pytest.fixture
def tree(tmp_path):
    root = str(tmp_path / 'data')
    expected = _write_tree(root)
    cfg = tmp_path / 'cfg.py'
    cfg.write_text(CFG.format(root=root))
    return dict(root=root, cfg=str(cfg), expected=expected)


def test_counts_by_hand_and_json(tree, tmp_path, capsys):
    tool = load_tool('class_frequencies')
    out = tmp_path / 'out' / 'counts.json'
    assert tool.main([tree['cfg'], '--no-progress', '--out', str(out)]) == 0
    text = capsys.readouterr().out
    data = json.loads(out.read_text())
    assert data['counts'] == tree['expected'].tolist()
    assert data['frames'] == 2
    # cube root by hand: car (empty/100)^(1/3); absent classes get the max
    empty = tree['expected'][0]
    assert data['weights_cube_root'][1] == pytest.approx(
        (empty / 100)**(1 / 3))
    assert data['weights_cube_root'][2] == pytest.approx(
        (empty / 20)**(1 / 3))  # bicycle absent -> the largest (pole's)
    assert 'class_weights=dict(counts=[' in text
    assert '| pole           |            20 |' in text
    # the printed config line round-trips into the model's weights
    line = [ln for ln in text.splitlines() if ln.startswith('model = ')][0]
    scope = {}
    exec(line, {}, scope)
    from sscp_plugin.core.class_frequencies import class_weights
    np.testing.assert_allclose(
        class_weights(scope['model']['class_weights']),
        data['weights_cube_root'])
    # --max-frames 1: only frame 0 (no pole)
    assert tool.main(
        [tree['cfg'], '--no-progress', '--max-frames', '1', '--out',
         str(out)]) == 0
    assert json.loads(out.read_text())['counts'][18] == 0


def test_errors_name_the_problem(tree, tmp_path, capsys):
    tool = load_tool('class_frequencies')
    assert tool.main([str(tmp_path / 'nope.py')]) == 2
    assert 'cannot read the config' in capsys.readouterr().err
    assert tool.main([tree['cfg'], '--split', 'val']) == 2
    assert 'has no val_dataloader.dataset' in capsys.readouterr().err
    # an unknown raw id in a label file: the file is named
    path = osp.join(tree['root'], 'sequences', '00', 'voxels', '000001.label')
    lab = np.zeros(N, np.uint16)
    lab[0] = 999
    write_voxel_labels(path, lab.reshape(DIMS))
    assert tool.main([tree['cfg'], '--no-progress']) == 2
    err = capsys.readouterr().err
    assert '000001.label' in err and '999' in err

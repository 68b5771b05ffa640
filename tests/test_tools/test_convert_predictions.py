"""tools/convert_predictions.py end to end on a tiny generated demo tree.

The demo's emulated segmentor output (sequences/08/predictions/*.label, raw
ids) is re-exported in each toolbox's format with the hand-written
``learning_map_inv`` table below, converted back with the tool, and must be
byte-identical to the original; the evaluation tool then scores it like
the original.
"""
import json
import os.path as osp
import sys

import numpy as np
import pytest

from sscp_plugin.fileio import read_point_labels
from tests.helpers.tool_server import run_script
from tests.helpers.toy_plugin import TOOLS, load_tool

TOOL = osp.join(TOOLS, 'convert_predictions.py')

#: Raw id of train ids 0..19 (semantic-kitti.yaml learning_map_inv).
RAW_OF_TRAIN = [
    0, 10, 11, 15, 18, 20, 30, 31, 32, 40, 44, 48, 49, 50, 51, 70, 71, 72, 80,
    81
]
TRAIN_OF_RAW = {r: t for t, r in enumerate(RAW_OF_TRAIN)}
FRAMES = ['000000', '000005']


@pytest.fixture(scope='module')
def tool():
    return load_tool('convert_predictions')


@pytest.fixture(scope='module')
def demo(tmp_path_factory):
    from sscp_plugin.demo import ensure_demo_data
    root = str(tmp_path_factory.mktemp('convert_demo') / 'demo')
    ensure_demo_data(
        root, sequences={'08': 2}, azimuth_steps=256, progress=False)
    preds = {}
    for frame in FRAMES:
        path = osp.join(root, 'sequences', '08', 'predictions',
                        f'{frame}.label')
        with open(path, 'rb') as f:
            preds[frame] = f.read()
    return root, preds


def train_ids(raw_bytes):
    raw = np.frombuffer(raw_bytes, np.uint32)
    return np.array([TRAIN_OF_RAW[int(r)] for r in raw])


def assert_identical(out, preds):
    for frame, data in preds.items():
        path = osp.join(out, 'sequences', '08', 'predictions',
                        f'{frame}.label')
        with open(path, 'rb') as f:
            assert f.read() == data, path


def test_pointcept_round_trip_and_same_score(tool, demo, tmp_path, capsys):
    root, preds = demo
    src = tmp_path / 'result'
    src.mkdir()
    for frame, data in preds.items():  # Pointcept: car = 0
        np.save(src / f'08_{frame}_pred.npy', train_ids(data) - 1)
    out = str(tmp_path / 'out')
    assert tool.main(
        ['pointcept',
         str(src), out, '--data-root', root, '--no-progress']) == 0
    text = capsys.readouterr().out
    assert 'wrote 2 prediction files' in text and "'zero_based'" in text
    assert 'id-space check vs GT labels' in text  # it ran
    assert_identical(out, preds)
    ev = load_tool('eval_pseudo_labels')
    res = []
    for pred_root in (root, out):
        js = str(tmp_path / f'{len(res)}.json')
        assert ev.main([root, pred_root, '--out', js, '--no-progress']) == 0
        with open(js) as f:
            res.append(json.load(f)['metrics'])
    assert res[0] == res[1]


def test_openpcseg_index_names(tool, demo, tmp_path, capsys):
    root, preds = demo
    src = tmp_path / 'infer'
    src.mkdir()
    # OpenPCSeg enumerates the val scans: demo val = 08/000000, 08/000005
    for i, frame in enumerate(FRAMES):
        np.save(src / f'{i:010d}.npy', train_ids(preds[frame]))
    out = str(tmp_path / 'out')
    assert tool.main([
        'openpcseg',
        str(src), out, '--data-root', root, '--split', 'val', '--no-progress'
    ]) == 0
    assert_identical(out, preds)
    # Without any frame order the tool explains what is missing
    assert tool.main(['openpcseg', str(src), out, '--no-progress']) == 2
    assert '--frame-list FILE' in capsys.readouterr().err


def test_mmdet3d_preds_dir(tool, demo, tmp_path):
    root, preds = demo
    src = tmp_path / 'outputs' / 'preds'
    src.mkdir(parents=True)
    for frame, data in preds.items():  # mmdet3d: car = 0
        mask = (train_ids(data) - 1).tolist()
        (src / f'{frame}.json').write_text(
            json.dumps({'pts_semantic_mask': mask}))
    out = str(tmp_path / 'out')
    assert tool.main([
        'mmdet3d',
        str(tmp_path / 'outputs'), out, '--sequence', '08', '--data-root',
        root, '--no-progress'
    ]) == 0
    assert_identical(out, preds)


def test_wrong_id_space_exit_code(tool, demo, tmp_path, capsys):
    root, preds = demo
    src = tmp_path / 'result'
    src.mkdir()
    for frame, data in preds.items():
        np.save(src / f'08_{frame}_pred.npy', train_ids(data) - 1)
    out = str(tmp_path / 'out')
    assert tool.main([
        'pointcept',
        str(src), out, '--data-root', root, '--id-space', 'learning_map',
        '--no-progress'
    ]) == 2
    err = capsys.readouterr().err
    assert err.startswith('error: ') and '--id-space zero_based' in err
    assert tool.main([
        'pointcept',
        str(src), out, '--data-root', root, '--id-space', 'learning_map',
        '--no-id-check', '--no-progress'
    ]) == 0
    got = read_point_labels(
        osp.join(out, 'sequences', '08', 'predictions', '000000.label'))
    shifted = [RAW_OF_TRAIN[t - 1] for t in train_ids(preds['000000'])]
    np.testing.assert_array_equal(got, shifted)


def test_cli_subprocess(demo, tmp_path):
    root, preds = demo
    src = tmp_path / 'result'
    src.mkdir()
    for frame, data in preds.items():
        np.save(src / f'08_{frame}_pred.npy', train_ids(data) - 1)
    out = str(tmp_path / 'out')
    res = run_script([
        sys.executable, TOOL, 'pointcept',
        str(src), out, '--data-root', root
    ],
                     capture_output=True,
                     text=True,
                     timeout=300)
    assert res.returncode == 0, res.stderr
    assert '2/2' in res.stderr  # the progress bar
    assert_identical(out, preds)

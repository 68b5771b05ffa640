"""Bad-input catalog (reliability issue 7: "Bad inputs" and "Safety").

Every case builds its bad input in ``tmp_path`` and runs it through the path
a user meets: the dataset pipeline (``SemanticKittiSSCDataset[i]``), the
model's ``val_step``, ``tools/train.py`` / ``tools/test.py``, the Runner's
checkpoint hook, the submission writer. Each checks

* the exception type (exactly ours: ``SSCDataError``, ``ValueError``,
  ``KeyError``, ``CheckpointLoadError``) and that the last traceback frame
  lies in ``sscp_plugin`` (raised by our checks, not an ``IndexError`` deep in
  numpy or torch);
* that the message names the file (or frame / config key) and says what is
  wrong;
* for writers, that nothing half-written is left behind.

The documented graceful paths (NaN points kept and skipped; empty and
out-of-grid scans with ``'warn'``; missing pseudo-labels with
``missing='unknown'``) are checked for their logged warning and for a right
output (an independent clean run, or the definition of UNKNOWN).

With ``SSCP_CATALOG_OUT=FILE`` the messages met here are written to FILE
(JSON, ``{case: [type, message]}``): docs/reliability.md's bad-input table is
copied from a real run.
"""
import json
import logging
import os
import os.path as osp
import shutil
import sys
from typing import Callable, Dict, List, NamedTuple, Optional

import numpy as np
import pytest
import torch
from mmengine.dataset import pseudo_collate
from mmengine.fileio import get_file_backend
from mmengine.logging import MMLogger
from mmengine.registry import DefaultScope
from mmengine.runner import load_checkpoint

import sscp_plugin  # noqa: F401  (registries, checkpoint loaders, backend)
from sscp_plugin.core.grid import VoxelGrid
from sscp_plugin.core.label_map import LEARNING_MAP
from sscp_plugin.datasets import SemanticKittiSSCDataset
from sscp_plugin.datasets.transforms import BuildPriorTensor, RaycastVisibility
from sscp_plugin.evaluation import SubmissionWriter
from sscp_plugin.fileio import (SSCDataError, write_point_labels, write_scan,
                                write_voxel_labels, write_voxel_mask)
from sscp_plugin.registry import MODELS, build_in_scope
from sscp_plugin.utils import (WEIGHTS_ONLY_ENV, CheckpointLoadError,
                               load_external_weights, load_torch_file,
                               set_weights_only)
from sscp_plugin.utils.checkpoint import AtomicLocalBackend
from sscp_plugin.utils.setup_env import UnregisteredTypeError
from tests.helpers.tool_server import run_script
from tests.helpers.toy_plugin import CONFIG_NAME, TOOLS, write_toy_files

DIMS = (256, 256, 32)
N = 64
SEQ, FRAME = '00', '000000'
TOKEN = f'{SEQ}/{FRAME}'
# 21-state layout of the paper: classes 1..19 -> 0..18, EMPTY 19, UNKNOWN 20
EMPTY_21, UNKNOWN_21 = 19, 20
UNKNOWN_RAW_ID = 7  # no such id in semantic-kitti.yaml's learning_map

CATALOG: Dict[str, List[str]] = {}


@pytest.fixture(scope='module', autouse=True)
def _write_catalog():
    yield
    out = os.environ.get('SSCP_CATALOG_OUT')
    if out:
        with open(out, 'w', encoding='utf-8') as f:
            json.dump(CATALOG, f, indent=1)


def record(case: str, value, kind: str = 'warning') -> None:
    """Keep the message of ``case`` (an exception, or a logged/printed text
    of ``kind``) for the docs/reliability.md table."""
    if isinstance(value, BaseException):
        CATALOG[case] = [type(value).__name__, str(value)]
    else:
        CATALOG[case] = [kind, str(value)]


def assert_clear(info: pytest.ExceptionInfo, exc_type: type,
                 phrases: List[str]) -> str:
    """Exact type, every phrase in the message, raised from our code."""
    msg = str(info.value)
    assert type(info.value) is exc_type, (type(info.value), msg)
    for phrase in phrases:
        assert phrase in msg, f'{phrase!r} not in {msg!r}'
    last = info.traceback[-1]
    assert f'{os.sep}sscp_plugin{os.sep}' in str(last.path), \
        f'raised from {last.path}:{last.lineno}, not by an sscp_plugin check'
    return msg


@pytest.fixture
def warnings_logged():
    """WARNING records of mmengine's current logger (what print_log emits)."""
    records: List[logging.LogRecord] = []

    class _Keep(logging.Handler):

        def emit(self, record):
            records.append(record)

    logger = MMLogger.get_current_instance()
    handler = _Keep(level=logging.WARNING)
    logger.addHandler(handler)
    yield records
    logger.removeHandler(handler)


def only_warning(records, *phrases) -> str:
    msgs = [
        r.getMessage() for r in records
        if all(p in r.getMessage() for p in phrases)
    ]
    assert len(msgs) == 1, ([r.getMessage() for r in records], phrases)
    return msgs[0]


# --------------------------------------------------------------------------- #
# a one-frame SemanticKITTI tree (full 256 x 256 x 32 voxel files)
def clean_points(n: int = N, seed: int = 0) -> np.ndarray:
    """Points well inside the grid (x 2..20 m, |y| < 5 m, |z| < 1.5 m)."""
    rng = np.random.default_rng(seed)
    return np.c_[rng.uniform(2, 20, n),
                 rng.uniform(-5, 5, n),
                 rng.uniform(-1.5, 1.5, n),
                 rng.uniform(0, 1, n)].astype(np.float32)


def raw_ids(n: int = N, seed: int = 1) -> np.ndarray:
    # car, road, building, vegetation: all in the learning_map
    return np.random.default_rng(seed).choice([10, 40, 50, 70], n)


class Tree:
    """``root/sequences/00`` with scan, labels, predictions and voxels of
    frame 000000 (pseudo_label_root = root)."""

    def __init__(self,
                 root,
                 points: Optional[np.ndarray] = None,
                 labels: Optional[np.ndarray] = None) -> None:
        self.root = str(root)
        seq = osp.join(self.root, 'sequences', SEQ)
        self.scan = osp.join(seq, 'velodyne', f'{FRAME}.bin')
        self.labels = osp.join(seq, 'labels', f'{FRAME}.label')
        self.pred = osp.join(seq, 'predictions', f'{FRAME}.label')
        self.vox_bin = osp.join(seq, 'voxels', f'{FRAME}.bin')
        self.vox_label = osp.join(seq, 'voxels', f'{FRAME}.label')
        self.vox_invalid = osp.join(seq, 'voxels', f'{FRAME}.invalid')
        points = clean_points() if points is None else points
        labels = raw_ids(len(points)) if labels is None else labels
        write_scan(self.scan, points)
        write_point_labels(self.labels, labels)
        # the 'segmentor' calls buildings vegetation (row by row)
        write_point_labels(self.pred, np.where(labels == 50, 70, labels))
        write_voxel_mask(self.vox_bin, np.zeros(DIMS, bool))
        gt = np.zeros(DIMS, np.uint16)
        gt[10:20, 120:130, 8] = 40  # road
        write_voxel_labels(self.vox_label, gt)
        write_voxel_mask(self.vox_invalid, np.zeros(DIMS, bool))

    @property
    def names(self) -> Dict[str, str]:
        return dict(
            scan=self.scan,
            labels=self.labels,
            pred=self.pred,
            vox_bin=self.vox_bin,
            vox_label=self.vox_label,
            vox_invalid=self.vox_invalid,
            token=TOKEN)

    def dataset(self,
                pipeline: Optional[list] = None,
                **kwargs) -> SemanticKittiSSCDataset:
        return SemanticKittiSSCDataset(
            data_root=self.root,
            sequences=[SEQ],
            pseudo_label_root=self.root,
            pipeline=full_pipeline() if pipeline is None else pipeline,
            **kwargs)


def full_pipeline(scan: Optional[dict] = None,
                  pseudo: Optional[dict] = None,
                  vis: Optional[dict] = None,
                  pack=('prior', )) -> List[dict]:
    """The paper's recipe (configs/_base_/datasets/semantickitti_ssc.py)."""
    return [
        dict(type='LoadLidarScan', **(scan or {})),
        dict(type='LoadSSCTarget'),
        dict(
            type='LoadPseudoLabels',
            **dict(dict(source='label'), **(pseudo or {}))),
        dict(type='RaycastVisibility', **(vis or {})),
        dict(type='BuildPriorTensor'),
        dict(type='PackSSCInputs', keys=pack)
    ]


def put(path: str, data: bytes) -> None:
    """Overwrite a file in place (the damage, not our writer)."""
    with open(path, 'wb') as f:
        f.write(data)


def truncate(path: str, size: int) -> None:
    with open(path, 'rb') as f:
        data = f.read()
    put(path, data[:size])


def with_nan_rows(points: np.ndarray) -> np.ndarray:
    out = points.copy()
    out[3, 0] = np.nan
    out[10, 2] = np.inf
    return out


# --------------------------------------------------------------------------- #
# the data catalog
class Case(NamedTuple):
    id: str
    damage: Callable[[Tree], None]
    phrases: List[str]
    exc: type = SSCDataError
    pipeline: Optional[List[dict]] = None
    points: Optional[Callable[[], np.ndarray]] = None
    at_init: bool = False  # raised when the dataset is built
    dataset_kwargs: Optional[dict] = None


def _nothing(tree: Tree) -> None:
    pass


GRID_TEXT = 'x [0, 51.2) y [-25.6, 25.6) z [-2, 4.4) m with z_offset=0'

DATA_CASES = [
    Case('truncated scan', lambda t: truncate(t.scan, 16 * N - 5),
         ['{scan}', f'scan size {16 * N - 5} bytes is not a multiple of 16']),
    Case(
        'point-label count != point count (GT labels)',
        lambda t: write_point_labels(t.labels, raw_ids(N - 1)),
        ['{labels}', f'{N - 1} labels for a scan of {N} points'],
        pipeline=full_pipeline(pseudo=dict(source='gt'))),
    Case('point-label count != point count (pseudo-labels)',
         lambda t: write_point_labels(t.pred, raw_ids(N + 3)),
         ['{pred}', f'{N + 3} labels for a scan of {N} points']),
    Case(
        "NaN/inf points with nonfinite='raise'",
        _nothing,
        ['{scan}', f'2 of {N} points have a NaN/inf value (rows [3, 10])'],
        pipeline=full_pipeline(scan=dict(nonfinite='raise')),
        points=lambda: with_nan_rows(clean_points())),
    Case('empty scan (0 bytes)', lambda t: put(t.scan, b''),
         ['{scan}', 'the scan holds no points (0 bytes)', "empty='warn'"]),
    Case(
        'scan of NaN/inf points only',
        _nothing,
        ['{scan}', f'holds no finite point (all {N} have a NaN/inf value)'],
        points=lambda: np.full((N, 4), np.nan, np.float32)),
    Case(
        'all points outside the grid (behind the sensor)',
        _nothing, [
            'RaycastVisibility', 'frame {token} ({scan})',
            f'none of its {N} valid points lies inside the grid', GRID_TEXT,
            'priors would be all UNKNOWN', "out_of_grid='warn'"
        ],
        points=lambda: clean_points() * np.array([-1, 1, 1, 1], np.float32)),
    Case(
        'all points outside the grid (millimetres, no visibility prior)',
        _nothing, [
            'BuildPriorTensor', 'frame {token} ({scan})',
            f'none of its {N} valid points lies inside the grid', GRID_TEXT,
            'another frame or unit'
        ],
        pipeline=[
            dict(type='LoadLidarScan'),
            dict(type='LoadPseudoLabels', source='label'),
            dict(type='BuildPriorTensor', visibility=False),
            dict(type='PackSSCInputs')
        ],
        points=lambda: clean_points() * np.float32(1000)),
    Case('voxel label file of wrong size',
         lambda t: truncate(t.vox_label, 1000),
         ['{vox_label}', 'voxel label file has 1000 bytes, expected 4194304']),
    Case('voxel .invalid file of wrong size',
         lambda t: put(t.vox_invalid, b'\0' * (DIMS[0] * DIMS[1] * 4 + 1)), [
             '{vox_invalid}', 'packed voxel file has 262145 bytes, expected '
             '262144'
         ]),
    Case(
        'voxel .bin file of wrong size (LoadVoxelOccupancy)',
        lambda t: truncate(t.vox_bin, 100),
        ['{vox_bin}', 'packed voxel file has 100 bytes, expected 262144'],
        pipeline=[dict(type='LoadVoxelOccupancy')]),
    Case(
        "voxel .bin file of wrong size (z_offset='auto' detection)",
        lambda t: truncate(t.vox_bin, 100),
        ['{vox_bin}', 'packed voxel file has 100 bytes, expected 262144'],
        at_init=True,
        dataset_kwargs=dict(z_offset='auto')),
    Case(
        'missing pseudo-label file', lambda t: os.remove(t.pred),
        ['{pred}', 'file not found', 'pseudo_label_root', "missing='unknown'"
         ]),
    Case(
        'raw label ids unknown to learning_map (GT point labels)',
        lambda t: write_point_labels(t.labels, np.r_[raw_ids(
            N - 1), UNKNOWN_RAW_ID]), [
                '{labels}', f'raw label ids [{UNKNOWN_RAW_ID}] are not in the '
                'learning_map'
            ],
        pipeline=full_pipeline(pseudo=dict(source='gt'))),
    Case(
        'raw label ids unknown to learning_map (pseudo-labels)',
        lambda t: write_point_labels(
            t.pred, np.r_[raw_ids(N - 2), 300, UNKNOWN_RAW_ID]),
        [
            '{pred}', f'raw label ids [{UNKNOWN_RAW_ID}, 300] are not in the '
            'learning_map'
        ]),
    Case(
        'raw label ids unknown to learning_map (voxel labels)',
        lambda t: write_voxel_labels(t.vox_label,
                                     np.full(DIMS, UNKNOWN_RAW_ID, np.uint16)),
        [
            '{vox_label}', f'raw label ids [{UNKNOWN_RAW_ID}] are not in the '
            'learning_map'
        ]),
]


def test_catalog_ids_are_unknown_raw_ids():
    # the catalog's premise, from semantic-kitti.yaml
    assert UNKNOWN_RAW_ID not in LEARNING_MAP and 300 not in LEARNING_MAP


@pytest.mark.parametrize('case', DATA_CASES, ids=[c.id for c in DATA_CASES])
def test_data_catalog(case, tmp_path):
    tree = Tree(tmp_path, points=case.points() if case.points else None)
    case.damage(tree)
    phrases = [p.format(**tree.names) for p in case.phrases]
    kwargs = case.dataset_kwargs or {}
    if case.at_init:
        with pytest.raises(case.exc) as info:
            tree.dataset(case.pipeline, **kwargs)
    else:
        ds = tree.dataset(case.pipeline, **kwargs)
        with pytest.raises(case.exc) as info:
            ds[0]
    assert_clear(info, case.exc, phrases)
    record(case.id, info.value)


def test_points_outside_grid_as_torch_tensor():
    """The check also runs on tensors (the torch ray-casting path)."""
    pts = torch.from_numpy(clean_points()) + torch.tensor([0., 0., 50., 0.])
    with pytest.raises(SSCDataError) as info:
        RaycastVisibility(backend='torch')(dict(points=pts, token=TOKEN))
    assert_clear(
        info, SSCDataError,
        [f'frame {TOKEN}', f'none of its {N} valid points', 'z [', 'z_offset'])


def test_out_of_grid_check_matches_the_voxelization_rule():
    """No false alarm: the check raises exactly when no point is voxelized
    (finite, non-zero range, inside the grid after z_offset) -- boundary
    points included -- and never for a scan without a valid point."""
    grid = VoxelGrid(
        min_bound=(0.0, -1.6, -0.8), voxel_size=0.2, dims=(16, 16, 8))
    rng = np.random.default_rng(0)
    raised = passed = 0
    for trial in range(150):
        z_offset = (0, 1, -1)[trial % 3]
        n = int(rng.integers(0, 5))
        pts = np.c_[rng.uniform(-1, 4, (n, 3)), np.zeros(n)].astype(np.float32)
        for row, value in ((0, np.nan), (1, 0.0)):  # non-finite, zero range
            if n > row and rng.random() < 0.3:
                pts[row, :3] = value
        if n > 2 and rng.random() < 0.5:  # on the top face (excluded)
            pts[2] = (1.0, 0.0, 0.8 - 0.2 * z_offset, 0)
        g = grid.with_z_offset(z_offset)
        _, keep = g.points_to_voxels(pts)
        finite = np.isfinite(pts[:, :3]).all(axis=1)
        valid = finite & (np.abs(pts[:, :3]).sum(axis=1) > 0)
        expect_error = valid.any() and not (keep & valid).any()
        t = BuildPriorTensor(semantic=False, visibility=False, grid=grid)
        frame = dict(points=pts, token=TOKEN, z_offset=z_offset)
        if expect_error:
            with pytest.raises(SSCDataError, match='none of its'):
                t(frame)
            raised += 1
        else:
            t(frame)
            passed += 1
    assert raised > 20 and passed > 20  # both branches exercised


# --------------------------------------------------------------------------- #
# documented graceful paths: logged, and the output is right
def test_nonfinite_points_kept_skipped_and_logged(tmp_path, warnings_logged):
    pts, labels = clean_points(), raw_ids()
    bad = Tree(tmp_path / 'bad', with_nan_rows(pts), labels)
    keep = np.ones(N, bool)
    keep[[3, 10]] = False
    clean = Tree(tmp_path / 'clean', pts[keep], labels[keep])
    pack = ('prior', 'points', 'pts_semantic_mask')
    out = bad.dataset(full_pipeline(pack=pack))[0]['inputs']
    ref = clean.dataset(full_pipeline(pack=pack))[0]['inputs']
    # kept (the per-point labels stay aligned with the scan) ...
    assert out['points'].shape == (N, 4)
    np.testing.assert_array_equal(out['pts_semantic_mask'][keep],
                                  ref['pts_semantic_mask'])
    # ... and skipped: the prior equals the one of the scan without them
    assert torch.equal(out['prior'], ref['prior'])
    msg = only_warning(warnings_logged, bad.scan)
    assert f'2 of {N} points have a NaN/inf value' in msg
    assert 'skipped by the priors and models' in msg
    record("NaN/inf points (default nonfinite='warn')", msg)


def test_empty_scan_warn_gives_all_unknown(tmp_path, warnings_logged):
    tree = Tree(tmp_path)
    put(tree.scan, b'')
    write_point_labels(tree.pred, np.zeros(0, np.uint32))
    out = tree.dataset(full_pipeline(scan=dict(empty='warn')))[0]
    assert (out['inputs']['prior'] == UNKNOWN_21).all()
    msg = only_warning(warnings_logged, tree.scan)
    assert 'holds no points (0 bytes)' in msg and TOKEN in msg
    record("empty scan with LoadLidarScan(empty='warn')", msg)


def test_out_of_grid_warn_gives_all_unknown(tmp_path, warnings_logged):
    behind = clean_points() * np.array([-1, 1, 1, 1], np.float32)
    tree = Tree(tmp_path, behind)
    out = tree.dataset(full_pipeline(vis=dict(out_of_grid='warn')))[0]
    # rays away from the grid mark nothing in it: no return, no free space
    assert (out['inputs']['prior'] == UNKNOWN_21).all()
    msg = only_warning(warnings_logged, f'frame {TOKEN}')
    assert tree.scan in msg and 'none of its' in msg
    record("all points outside the grid with out_of_grid='warn'", msg)


def test_missing_pseudo_labels_unknown(tmp_path, warnings_logged):
    tree = Tree(tmp_path)
    os.remove(tree.pred)
    pack = ('prior', 'pts_semantic_mask')
    out = tree.dataset(
        full_pipeline(pseudo=dict(missing='unknown'), pack=pack))[0]['inputs']
    assert (out['pts_semantic_mask'] == 0).all()  # all unlabelled
    prior = out['prior']
    assert (prior < EMPTY_21).sum() == 0  # no class state anywhere
    assert (prior == EMPTY_21).any()  # visibility still marks free space
    msg = only_warning(warnings_logged, tree.pred)
    assert 'file not found' in msg and f'all {N} points unlabelled' in msg
    record("missing pseudo-label file with missing='unknown'", msg)


# --------------------------------------------------------------------------- #
# prior states vs. the model's input layer
def test_num_states_mismatch_through_val_step(tmp_path):
    tree = Tree(tmp_path)
    # visibility-only prior: OCCUPIED / EMPTY / UNKNOWN = 3 states
    ds = tree.dataset([
        dict(type='LoadLidarScan'),
        dict(type='RaycastVisibility'),
        dict(type='BuildPriorTensor', semantic=False),
        dict(type='LoadSSCTarget'),
        dict(type='PackSSCInputs')
    ])
    model = build_in_scope(MODELS, dict(type='LMSCNetSS', num_states=21))
    with pytest.raises(ValueError) as info:
        model.val_step(pseudo_collate([ds[0]]))
    assert_clear(info, ValueError,
                 ['num_states=3', 'num_states=21', 'Set model.num_states=3'])
    record('prior num_states != model input states', info.value)


# --------------------------------------------------------------------------- #
# tools, Runner and checkpoints (toy model of tests/helpers/toy_plugin.py)
def _load_tool(name: str):
    import importlib.util
    spec = importlib.util.spec_from_file_location(
        f'sscp_bad_inputs_tool_{name}', osp.join(TOOLS, f'{name}.py'))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class Toy(NamedTuple):
    dir: str
    cfg: str
    ckpt: str


_RUNS = iter(range(10**6))


def run_tool(tool, args: List[str], work_dir) -> object:
    """``tools/<tool>.py main(args)`` in-process, with a unique experiment
    name (mmengine keys its logger and message hub by it)."""
    return tool.main(
        list(args) + [
            '--work-dir',
            str(work_dir), '--cfg-options',
            f'experiment_name=bad_inputs_{os.getpid()}_{next(_RUNS)}'
        ])


@pytest.fixture(scope='module')
def tools():
    return dict(train=_load_tool('train'), test=_load_tool('test'))


@pytest.fixture(scope='module')
def toy(tmp_path_factory, tools):
    """The toy plugin on sys.path and one trained checkpoint (1 epoch)."""
    d = tmp_path_factory.mktemp('toy')
    cfg = write_toy_files(d)
    saved_scope = dict(DefaultScope._instance_dict)
    with pytest.MonkeyPatch.context() as mp:
        mp.syspath_prepend(str(d))
        mp.setenv('LOCAL_RANK', '0')
        run_tool(tools['train'], [cfg], d / 'work')
        DefaultScope._instance_dict.clear()
        DefaultScope._instance_dict.update(saved_scope)
        yield Toy(str(d), cfg, str(d / 'work' / 'epoch_1.pth'))


@pytest.fixture(autouse=True)
def _weights_only_policy(monkeypatch):
    monkeypatch.delenv(WEIGHTS_ONLY_ENV, raising=False)
    set_weights_only(None)
    yield
    set_weights_only(None)


@pytest.mark.parametrize('damage', ['truncated', 'garbage'])
def test_corrupt_checkpoint_through_test_tool(toy, tools, tmp_path, damage):
    with open(toy.ckpt, 'rb') as f:
        data = f.read()
    bad = tmp_path / f'{damage}.pth'
    bad.write_bytes(data[:len(data) // 2] if damage ==
                    'truncated' else b'this is not a checkpoint\n' * 40)
    with pytest.raises(CheckpointLoadError) as info:
        run_tool(tools['test'], [toy.cfg, str(bad)], tmp_path / 'wd')
    assert_clear(info, CheckpointLoadError, [
        str(bad), 'truncated, corrupt or not a torch checkpoint',
        'resume from an earlier checkpoint'
    ])
    record(f'{damage} checkpoint (tools/test.py CONFIG CKPT)', info.value)


def test_unregistered_type_through_train_script(toy, tmp_path):
    cfg = tmp_path / 'nosuch.py'
    cfg.write_text(f"_base_ = [{osp.join(toy.dir, CONFIG_NAME)!r}]\n"
                   "model = dict(type='NoSuchModel')\n")
    env = dict(
        os.environ,
        OMP_NUM_THREADS='1',
        PYTHONPATH=os.pathsep.join([toy.dir] +
                                   ([os.environ['PYTHONPATH']] if os.environ.
                                    get('PYTHONPATH') else [])))
    env.pop('LOCAL_RANK', None)
    proc = run_script([
        sys.executable,
        osp.join(TOOLS, 'train.py'),
        str(cfg), '--work-dir',
        str(tmp_path / 'wd')
    ],
                      cwd=str(tmp_path),
                      env=env,
                      capture_output=True,
                      text=True,
                      timeout=240)
    out = proc.stdout + proc.stderr
    assert proc.returncode != 0
    assert 'NoSuchModel is not in the sscp::model registry' in out
    assert "custom_imports=dict(imports=['sscp_plugin'])" in out
    # the last traceback line is our hint, not a quoted one-line repr
    last = out.strip().splitlines()
    tail = '\n'.join(last[-3:])
    assert 'UnregisteredTypeError: NoSuchModel is not in the' in tail
    assert last[-1].startswith('Hint: sscp_plugin modules are registered')
    record(
        "unregistered type in a config (type='NoSuchModel', "
        'tools/train.py)',
        '\n'.join(last[-2:]),
        kind='printed')


def test_config_without_custom_imports_or_default_scope(
        tools, tmp_path, monkeypatch):
    cfg = tmp_path / 'no_scope.py'
    cfg.write_text("model = dict(type='LMSCNetSS', num_states=21)\n")
    monkeypatch.setenv('LOCAL_RANK', '0')
    with pytest.raises(KeyError) as info:
        run_tool(tools['train'], [str(cfg)], tmp_path / 'wd')
    assert_clear(info, UnregisteredTypeError, [
        'LMSCNetSS is not in the mmengine::model registry',
        "custom_imports=dict(imports=['sscp_plugin'])", "default_scope='sscp'"
    ])
    record("config without custom_imports / default_scope, type='LMSCNetSS'",
           info.value)


# --------------------------------------------------------------------------- #
# checkpoint safety: a pickle bomb is never executed by the weights-only paths
class Bomb:
    """Unpickling this copies a file to ``marker``: stands for any code."""

    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return (shutil.copyfile, (osp.abspath(__file__), self.marker))


@pytest.fixture
def bomb(toy, tmp_path):
    state = load_torch_file(toy.ckpt, weights_only=False)['state_dict']
    marker = tmp_path / 'EXECUTED'
    path = tmp_path / 'evil.pth'
    torch.save(
        dict(state_dict=state, meta=dict(epoch=1), payload=Bomb(str(marker))),
        str(path))
    return path, marker


def test_bomb_is_live_when_trusted(bomb):
    """Control: a trusted load does run it, so the checks below are real."""
    path, marker = bomb
    load_torch_file(str(path), weights_only=False)
    assert marker.is_file()


ROUTES = [
    'tools/test.py weights-only://CKPT',
    'tools/test.py --cfg-options checkpoint_weights_only=True',
    f'{WEIGHTS_ONLY_ENV}=1 + tools/test.py', 'load_external_weights',
    'load_from = https:// URL'
]


@pytest.mark.parametrize('route', ROUTES)
def test_weights_only_paths_never_run_a_pickle_bomb(route, toy, tools, bomb,
                                                    tmp_path, monkeypatch):
    path, marker = bomb
    named = str(path)
    with pytest.raises(CheckpointLoadError) as info:
        if route == ROUTES[0]:
            run_tool(tools['test'], [toy.cfg, f'weights-only://{path}'],
                     tmp_path / 'wd')
        elif route == ROUTES[1]:
            run_tool(tools['test'], [
                toy.cfg,
                str(path), '--cfg-options', 'checkpoint_weights_only=True'
            ], tmp_path / 'wd')
        elif route == ROUTES[2]:
            monkeypatch.setenv(WEIGHTS_ONLY_ENV, '1')
            run_tool(tools['test'], [toy.cfg, str(path)], tmp_path / 'wd')
        elif route == ROUTES[3]:
            load_external_weights(str(path))
        else:  # a download: reuse torch hub's cache, no network
            monkeypatch.setenv('TORCH_HOME', str(tmp_path / 'torch_home'))
            cache = tmp_path / 'torch_home' / 'hub' / 'checkpoints'
            cache.mkdir(parents=True)
            shutil.copy(path, cache / 'evil.pth')
            named = 'https://models.invalid/sscp/evil.pth'
            model = build_in_scope(MODELS,
                                   dict(type='LMSCNetSS', num_states=21))
            load_checkpoint(model, named)
    assert_clear(info, CheckpointLoadError, [
        named, 'the non-weight global `shutil.copyfile`', 'weights_only=True',
        'nothing was executed'
    ])
    assert not marker.exists()
    record(f'pickle-bomb checkpoint via {route}', info.value)


def test_external_weights_through_test_tool(toy, tools, tmp_path):
    """A plain state dict (what external weights should be) loads through
    ``weights-only://`` and the test loop runs."""
    state = load_torch_file(toy.ckpt, weights_only=False)['state_dict']
    path = tmp_path / 'external.pth'
    torch.save(dict(state_dict=state, meta=dict(epoch=1)), str(path))
    metrics = run_tool(tools['test'], [toy.cfg, f'weights-only://{path}'],
                       tmp_path / 'wd')
    assert 'mIoU' in metrics


def test_runner_checkpoint_refused_in_weights_only_mode(toy, tools, tmp_path):
    """Our own Runner checkpoints need the trusted mode; the message says
    how, and names the refused mmengine global."""
    with pytest.raises(CheckpointLoadError) as info:
        run_tool(tools['test'], [toy.cfg, f'weights-only://{toy.ckpt}'],
                 tmp_path / 'wd')
    assert_clear(info, CheckpointLoadError, [
        toy.ckpt, 'the non-weight global `mmengine.', 'full mmengine Runner '
        'checkpoint', 'drop the weights-only:// prefix'
    ])
    record('own Runner checkpoint with weights-only://', info.value)


# --------------------------------------------------------------------------- #
# writers leave nothing half-written behind
def _fail_fsync_of(monkeypatch, name: str) -> None:
    """``os.fsync`` raises ENOSPC for the temp file of ``name`` (a full disk
    while writing it); other files are synced normally."""
    if not osp.isdir('/proc/self/fd'):
        pytest.skip('needs /proc/self/fd')
    real = os.fsync

    def fsync(fd):
        target = osp.basename(os.readlink(f'/proc/self/fd/{fd}'))
        if target.startswith(f'.{name}.') and target.endswith('.tmp'):
            raise OSError(28, 'No space left on device (injected)')
        return real(fd)

    monkeypatch.setattr(os, 'fsync', fsync)


def test_submission_writer_rejects_bad_prediction(tmp_path):
    pred = np.zeros(DIMS, np.uint8)
    pred[0, 0, 0] = 25  # not a train id (0..19)
    writer = SubmissionWriter(str(tmp_path / 'sub'), dims=DIMS)
    with pytest.raises(SSCDataError) as info:
        writer.write(dict(pred_ssc=pred, sequence='08', frame_id='000005'))
    path = osp.join(
        str(tmp_path), 'sub', 'sequences', '08', 'predictions', '000005.label')
    assert_clear(info, SSCDataError, [path, 'train ids must lie in [0, 20)'])
    assert not osp.exists(path)
    record('prediction with a value outside the train ids (SubmissionWriter)',
           info.value)


def test_submission_writer_crash_mid_write(tmp_path, monkeypatch):
    writer = SubmissionWriter(str(tmp_path), dims=DIMS)
    sample = dict(
        pred_ssc=np.ones(DIMS, np.uint8), sequence='08', frame_id='000005')
    path = writer.write(sample)
    with open(path, 'rb') as f:
        before = f.read()
    _fail_fsync_of(monkeypatch, '000005.label')
    with pytest.raises(OSError, match='No space left'):
        writer.write(dict(sample, pred_ssc=np.full(DIMS, 9, np.uint8)))
    with open(path, 'rb') as f:
        assert f.read() == before  # the previous file, complete
    assert os.listdir(osp.dirname(path)) == ['000005.label']  # no temp file


def test_checkpoint_save_crash_leaves_no_partial_file(toy, tools, tmp_path,
                                                      monkeypatch):
    work = tmp_path / 'work'
    assert type(get_file_backend(str(work / 'epoch_2.pth'))) \
        is AtomicLocalBackend
    monkeypatch.setenv('LOCAL_RANK', '0')
    _fail_fsync_of(monkeypatch, 'epoch_2.pth')
    with pytest.raises(OSError, match='No space left'):
        run_tool(tools['train'],
                 [toy.cfg, '--cfg-options', 'train_cfg.max_epochs=2'], work)
    names = sorted(os.listdir(work))
    assert 'epoch_1.pth' in names and 'epoch_2.pth' not in names
    assert not [n for n in names if n.endswith('.tmp')], names
    with open(work / 'last_checkpoint') as f:
        assert f.read().endswith('epoch_1.pth')
    load_torch_file(str(work / 'epoch_1.pth'))  # complete
    # the run resumes from the last complete checkpoint
    monkeypatch.undo()
    monkeypatch.setenv('LOCAL_RANK', '0')
    run_tool(tools['train'],
             [toy.cfg, '--resume', '--cfg-options', 'train_cfg.max_epochs=2'],
             work)
    assert load_torch_file(str(work / 'epoch_2.pth'))['meta']['epoch'] == 2

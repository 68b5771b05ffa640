"""CachedPriors: keys, hits, stale / corrupt entries, atomic writes, workers.

Synthetic frames on a reduced 32 x 32 x 8 grid keep every test fast; the
expected priors always come from running the wrapped transforms themselves
(the uncached path), never from the cache under test.
"""
import copy
import os
import os.path as osp

import numpy as np
import pytest
import torch

from sscp_plugin.core.label_map import SEMANTIC_KITTI
from sscp_plugin.datasets.transforms import CachedPriors, cached_priors
from sscp_plugin.fileio import write_point_labels
from sscp_plugin.fileio.prior_cache import (CACHE_META_FILE, PriorCacheError,
                                            diff_specs, read_cache_entry,
                                            write_cache_entry)
from sscp_plugin.registry import TRANSFORMS, build_in_scope

GRID = dict(min_bound=(0.0, -3.2, -0.8), voxel_size=0.2, dims=(32, 32, 8))
# raw SemanticKITTI ids: car 10, road 40, building 50, vegetation 70
RAW_IDS = np.array([10, 40, 50, 70], dtype=np.uint32)


def prior_cfgs(delta=0.2,
               margin=3,
               mode='ours',
               source='label',
               grid=GRID,
               semantic=True,
               visibility=True,
               **vis_kw):
    cfgs = []
    if semantic:
        cfgs.append(dict(type='LoadPseudoLabels', source=source))
    if visibility:
        cfgs.append(
            dict(
                type='RaycastVisibility',
                delta=delta,
                safety_margin=margin,
                mode=mode,
                grid=grid,
                **vis_kw))
    cfgs.append(
        dict(
            type='BuildPriorTensor',
            semantic=semantic,
            visibility=visibility,
            grid=grid))
    return cfgs


def make_frame(root, seq='00', frame='000000', seed=0, n=400, z_offset=0):
    """A scan inside the small grid + its raw labels (pred and 'GT')."""
    rng = np.random.default_rng(seed)
    pts = np.empty((n, 4), np.float32)
    pts[:, 0] = rng.uniform(0.5, 6.3, n)
    pts[:, 1] = rng.uniform(-3.1, 3.1, n)
    pts[:, 2] = rng.uniform(-0.7, 0.7, n)
    pts[:, 3] = rng.uniform(0, 1, n)
    d = osp.join(str(root), 'sequences', seq)
    pred = osp.join(d, 'predictions', frame + '.label')
    gt = osp.join(d, 'labels', frame + '.label')
    os.makedirs(osp.dirname(pred), exist_ok=True)
    os.makedirs(osp.dirname(gt), exist_ok=True)
    write_point_labels(pred, RAW_IDS[rng.integers(0, 4, n)])
    write_point_labels(gt, RAW_IDS[rng.integers(0, 4, n)])
    gt_ssc = rng.integers(0, 20, GRID['dims']).astype(np.uint8)
    gt_ssc[rng.random(GRID['dims']) < 0.1] = 255
    return dict(
        points=pts,
        pseudo_label_path=pred,
        pts_semantic_mask_path=gt,
        sequence=seq,
        frame_id=frame,
        token=f'{seq}/{frame}',
        sample_idx=int(frame),
        z_offset=z_offset,
        label_map=SEMANTIC_KITTI,
        gt_ssc=gt_ssc)


def fresh(cfgs, results):
    """The uncached result: the wrapped transforms on a copy."""
    out = copy.deepcopy(results)
    for c in cfgs:
        out = build_in_scope(TRANSFORMS, c)(out)
    return out


@pytest.fixture
def logs(monkeypatch):
    """Messages CachedPriors logs (through print_log)."""
    seen = []
    monkeypatch.setattr(cached_priors, 'print_log',
                        lambda msg, *a, **k: seen.append(str(msg)))
    return seen


@pytest.fixture
def frame(tmp_path):
    return make_frame(tmp_path / 'data')


def cached(tmp_path, cfgs=None, **kw):
    return CachedPriors(
        transforms=cfgs or prior_cfgs(),
        cache_root=str(tmp_path / 'cache'),
        **kw)


def tmp_files(root):
    return [
        osp.join(d, f) for d, _, fs in os.walk(root) for f in fs
        if f.endswith('.tmp')
    ]


# --------------------------------------------------------------------------- #
# hits
@pytest.mark.parametrize(
    'variant', ['sem+vis', 'vis', 'sem', 'baseline', 'oracle', 'denoised'])
def test_hit_returns_exactly_the_fresh_prior(tmp_path, frame, variant,
                                             monkeypatch):
    cfgs = dict(
        **{
            'sem+vis': prior_cfgs(),
            'vis': prior_cfgs(semantic=False),
            'sem': prior_cfgs(visibility=False),
            'baseline': prior_cfgs(semantic=False, visibility=False),
            'oracle': prior_cfgs(mode='oracle', source='gt'),
            'denoised': prior_cfgs(mode='denoised', source='gt')
        })[variant]
    expected = fresh(cfgs, frame)
    t = cached(tmp_path, cfgs, write=True)
    first = t(copy.deepcopy(frame))
    assert t.stats['miss'] == 1 and t.stats['written'] == 1
    np.testing.assert_array_equal(first['prior'], expected['prior'])

    # a hit must not run the wrapped transforms at all
    for inner in t.transforms:
        monkeypatch.setattr(inner, 'transform', _boom)
    second = t(copy.deepcopy(frame))
    assert t.stats['hit'] == 1
    assert second['prior'].dtype == np.uint8
    assert second['prior'].shape == tuple(GRID['dims'])
    np.testing.assert_array_equal(second['prior'], expected['prior'])
    assert second['num_states'] == expected['num_states']
    # hit and miss give the same keys: the wrapped transforms' extra outputs
    # (visibility, pts_semantic_mask) are dropped on both paths
    assert set(first) == set(second) == set(frame) | {'prior', 'num_states'}


def _boom(*args, **kwargs):
    raise AssertionError('the wrapped transform ran on a cache hit')


def test_extra_keys_come_from_the_cache_or_the_label_file(tmp_path, frame):
    cfgs = prior_cfgs()
    expected = fresh(cfgs, frame)
    keys = ('prior', 'num_states', 'visibility', 'pts_semantic_mask')
    t = cached(tmp_path, cfgs, write=True, keys=keys)
    t(copy.deepcopy(frame))
    out = t(copy.deepcopy(frame))
    assert t.stats['hit'] == 1
    np.testing.assert_array_equal(out['visibility'], expected['visibility'])
    np.testing.assert_array_equal(out['pts_semantic_mask'],
                                  expected['pts_semantic_mask'])
    entry = read_cache_entry(t.entry_path(frame))
    assert 'visibility' in entry


def test_entry_without_requested_visibility_is_completed(tmp_path, frame):
    cfgs = prior_cfgs()
    plain = cached(tmp_path, cfgs, write=True)
    plain(copy.deepcopy(frame))
    assert 'visibility' not in read_cache_entry(plain.entry_path(frame))
    t = cached(
        tmp_path, cfgs, write=True, keys=('prior', 'num_states', 'visibility'))
    out = t(copy.deepcopy(frame))
    assert t.stats['incomplete'] == 1 and t.stats['written'] == 1
    np.testing.assert_array_equal(out['visibility'],
                                  fresh(cfgs, frame)['visibility'])
    assert 'visibility' in read_cache_entry(t.entry_path(frame))


# --------------------------------------------------------------------------- #
# keys
CHANGES = {
    'delta': (dict(cfgs=prior_cfgs(delta=0.1)), {}),
    'safety_margin': (dict(cfgs=prior_cfgs(margin=5)), {}),
    'mode': (dict(cfgs=prior_cfgs(mode='oracle')), {}),
    'mode_denoised': (dict(cfgs=prior_cfgs(mode='denoised')), {}),
    'source': (dict(cfgs=prior_cfgs(source='gt')), {}),
    'origin': (dict(cfgs=prior_cfgs(origin=(0.0, 0.0, 0.2))), {}),
    'grid': (dict(cfgs=prior_cfgs(grid=dict(GRID, dims=(32, 32, 16)))), {}),
    'voxel_size': (dict(cfgs=prior_cfgs(grid=dict(GRID, voxel_size=0.1))), {}),
    'semantic': (dict(cfgs=prior_cfgs(semantic=False)), {}),
    'z_offset': (dict(cfgs=prior_cfgs()), dict(z_offset=1)),
    'label_file': (dict(cfgs=prior_cfgs()),
                   dict(pseudo_label_path='/elsewhere/000000.label')),
}


@pytest.mark.parametrize('name', sorted(CHANGES))
def test_entry_changes_with_every_result_affecting_parameter(
        tmp_path, frame, name):
    change, res_change = CHANGES[name]
    base = cached(tmp_path)
    other = cached(tmp_path, change['cfgs'])
    assert base.entry_path(frame) != other.entry_path(
        dict(frame, **res_change))


def test_label_map_is_part_of_the_key(tmp_path, frame):
    from sscp_plugin.core.label_map import LabelMap
    lm = SEMANTIC_KITTI
    other = LabelMap(
        raw_labels=lm.raw_labels,
        learning_map={
            **lm.learning_map, 10: 2
        },
        learning_map_inv=lm.learning_map_inv,
        color_map_bgr=lm.color_map_bgr)
    t = cached(tmp_path)
    assert t.entry_path(frame) != t.entry_path(dict(frame, label_map=other))


IRRELEVANT = {
    'backend': dict(backend='torch'),
    'parallel': dict(parallel=False),
    'num_threads': dict(num_threads=1),
    'fallback_z_offset': dict(z_offset=1),  # results carry z_offset
    'oracle_ignore_in_ours_mode': dict(oracle_ignore='keep'),
}


@pytest.mark.parametrize('name', sorted(IRRELEVANT))
def test_entry_ignores_arguments_that_do_not_change_the_prior(
        tmp_path, frame, name):
    base = cached(tmp_path)
    other = cached(tmp_path, prior_cfgs(**IRRELEVANT[name]))
    assert base.settings_key == other.settings_key
    assert base.entry_path(frame) == other.entry_path(frame)


def test_missing_policy_is_not_in_the_key_but_never_hides_the_error(
        tmp_path, frame):
    from sscp_plugin.fileio import SSCDataError
    lenient, strict = prior_cfgs(), prior_cfgs()
    lenient[0]['missing'] = 'unknown'
    a, b = cached(tmp_path, lenient, write=True), cached(tmp_path, strict)
    assert a.entry_path(frame) == b.entry_path(frame)
    os.remove(frame['pseudo_label_path'])
    a(copy.deepcopy(frame))  # all points unlabelled, cached
    assert a.stats['written'] == 1
    a(copy.deepcopy(frame))
    assert a.stats['hit'] == 1
    with pytest.raises(SSCDataError, match='file not found'):
        b(copy.deepcopy(frame))


def test_oracle_ignore_matters_in_denoised_mode(tmp_path):
    a = cached(tmp_path, prior_cfgs(mode='denoised'))
    b = cached(tmp_path, prior_cfgs(mode='denoised', oracle_ignore='keep'))
    assert a.settings_key != b.settings_key
    # the ICIP oracle has no such option; neither has our prior
    c = cached(tmp_path, prior_cfgs(mode='oracle'))
    d = cached(tmp_path, prior_cfgs(mode='oracle', oracle_ignore='keep'))
    assert c.settings_key == d.settings_key != a.settings_key


def test_two_label_sources_live_side_by_side(tmp_path, frame):
    t = cached(tmp_path, write=True)
    other = make_frame(tmp_path / 'other_seg', seed=5)
    other['points'] = frame['points']  # same scan, another segmentor
    a = t(copy.deepcopy(frame))['prior']
    b = t(copy.deepcopy(other))['prior']
    assert t.stats['written'] == 2
    # both stay valid: no thrashing between the sources
    np.testing.assert_array_equal(t(copy.deepcopy(frame))['prior'], a)
    np.testing.assert_array_equal(t(copy.deepcopy(other))['prior'], b)
    assert t.stats['hit'] == 2 and t.stats['stale'] == 0


# --------------------------------------------------------------------------- #
# changed settings and stale entries are reported
def test_changed_setting_is_a_reported_miss(tmp_path, frame, logs):
    cached(tmp_path, write=True)(copy.deepcopy(frame))
    t = cached(tmp_path, prior_cfgs(delta=0.4), write=True)
    out = t(copy.deepcopy(frame))
    assert t.stats['miss'] == 1
    msg = '\n'.join(logs)
    assert 'delta: 0.2 -> 0.4' in msg, msg
    np.testing.assert_array_equal(out['prior'],
                                  fresh(prior_cfgs(delta=0.4), frame)['prior'])


def test_changed_z_offset_is_a_reported_miss(tmp_path, frame, logs):
    t = cached(tmp_path, write=True)
    t(copy.deepcopy(frame))
    t2 = cached(tmp_path, write=True)
    t2(dict(copy.deepcopy(frame), z_offset=1))
    assert t2.stats['miss'] == 1
    assert any('source.z_offset: 0 -> 1' in m for m in logs), logs


def test_stale_label_file_is_reported_and_recomputed(tmp_path, frame, logs):
    t = cached(tmp_path, write=True)
    old = t(copy.deepcopy(frame))['prior']
    path = t.entry_path(frame)
    # the segmentor's output is replaced (new content, new mtime)
    rng = np.random.default_rng(9)
    write_point_labels(frame['pseudo_label_path'],
                       RAW_IDS[rng.integers(0, 4, len(frame['points']))])
    st = os.stat(frame['pseudo_label_path'])
    os.utime(
        frame['pseudo_label_path'],
        ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    expected = fresh(prior_cfgs(), frame)['prior']
    assert not np.array_equal(expected, old)

    out = t(copy.deepcopy(frame))
    assert t.stats['stale'] == 1
    np.testing.assert_array_equal(out['prior'], expected)
    msg = '\n'.join(logs)
    assert path in msg and 'inputs.pseudo_labels.mtime_ns' in msg, msg
    # rewritten: valid again
    t(copy.deepcopy(frame))
    assert t.stats['hit'] == 1


def test_stale_points_raise_with_on_stale_error(tmp_path, frame):
    cached(tmp_path, write=True)(copy.deepcopy(frame))
    t = cached(tmp_path, on_stale='error')
    moved = copy.deepcopy(frame)
    moved['points'][:, 0] += 0.2
    with pytest.raises(PriorCacheError) as e:
        t(moved)
    assert t.entry_path(frame) in str(e.value)
    assert 'inputs.points' in str(e.value)


@pytest.mark.parametrize('mode', ['oracle', 'denoised'])
def test_oracle_entry_is_stale_when_the_target_changes(tmp_path, frame, mode):
    cfgs = prior_cfgs(mode=mode)
    cached(tmp_path, cfgs, write=True)(copy.deepcopy(frame))
    other = copy.deepcopy(frame)
    other['gt_ssc'][other['gt_ssc'] == 255] = 0  # e.g. with_invalid=False
    t = cached(tmp_path, cfgs, on_stale='error')
    with pytest.raises(PriorCacheError, match='inputs.gt_ssc'):
        t(other)


# --------------------------------------------------------------------------- #
# corrupt entries
def _truncate(path):
    with open(path, 'rb') as f:
        data = f.read()
    with open(path, 'wb') as f:
        f.write(data[:len(data) // 2])


def _garbage(path):
    with open(path, 'wb') as f:
        f.write(b'not a zip file at all')


@pytest.mark.parametrize('damage', [_truncate, _garbage])
def test_corrupt_entry_is_named_and_recomputed(tmp_path, frame, logs, damage):
    t = cached(tmp_path, write=True)
    t(copy.deepcopy(frame))
    path = t.entry_path(frame)
    damage(path)
    out = t(copy.deepcopy(frame))
    assert t.stats['corrupt'] == 1
    np.testing.assert_array_equal(out['prior'],
                                  fresh(prior_cfgs(), frame)['prior'])
    msg = '\n'.join(logs)
    assert path in msg and 'corrupt' in msg, msg
    read_cache_entry(path)  # rewritten, readable again


@pytest.mark.parametrize('damage', [_truncate, _garbage])
def test_corrupt_entry_raises_with_on_corrupt_error(tmp_path, frame, damage):
    cached(tmp_path, write=True)(copy.deepcopy(frame))
    t = cached(tmp_path, on_corrupt='error')
    path = t.entry_path(frame)
    damage(path)
    with pytest.raises(PriorCacheError) as e:
        t(copy.deepcopy(frame))
    assert path in str(e.value) and 'corrupt' in str(e.value)


def test_entry_with_a_wrong_grid_is_corrupt(tmp_path, frame):
    t = cached(tmp_path, write=True, on_corrupt='error')
    t(copy.deepcopy(frame))
    path = t.entry_path(frame)
    meta = read_cache_entry(path)['meta']
    write_cache_entry(path, np.zeros((8, 8, 8), np.uint8), meta)
    with pytest.raises(PriorCacheError, match=r'expected uint8 \(32, 32, 8\)'):
        t(copy.deepcopy(frame))
    write_cache_entry(path, np.full(GRID['dims'], 200, np.uint8), meta)
    with pytest.raises(PriorCacheError, match='num_states 21'):
        t(copy.deepcopy(frame))


def test_read_cache_entry_names_missing_arrays(tmp_path):
    path = str(tmp_path / 'x.npz')
    np.savez_compressed(path, something=np.zeros(3))
    with pytest.raises(PriorCacheError, match=r"x.npz.*\['meta', 'prior'\]"):
        read_cache_entry(path)


# --------------------------------------------------------------------------- #
# atomic writes
@pytest.mark.parametrize('exc', [OSError('disk full'), KeyboardInterrupt()])
def test_crash_mid_write_leaves_no_entry(tmp_path, frame, monkeypatch, exc):
    t = cached(tmp_path, write=True)
    path = t.entry_path(frame)
    seen_tmp = []
    real_fsync = os.fsync

    def crash(fd):
        real_fsync(fd)
        entry_tmp = [
            p for p in tmp_files(tmp_path / 'cache')
            if osp.dirname(p) == osp.dirname(path)
        ]
        if entry_tmp:  # the entry's temp file exists, the rename not yet
            seen_tmp.extend(entry_tmp)
            raise exc

    monkeypatch.setattr(os, 'fsync', crash)
    if isinstance(exc, OSError):
        out = t(copy.deepcopy(frame))  # training goes on without the entry
        assert t.stats['write_failed'] == 1
        np.testing.assert_array_equal(out['prior'],
                                      fresh(prior_cfgs(), frame)['prior'])
        with pytest.raises(OSError):  # the tool's path reports it
            t.precompute(copy.deepcopy(frame))
    else:
        with pytest.raises(KeyboardInterrupt):
            t(copy.deepcopy(frame))
    assert seen_tmp, 'the crash was not simulated after the temp file'
    assert not osp.exists(path)
    assert tmp_files(tmp_path / 'cache') == []


def test_precompute_statuses(tmp_path, frame):
    t = cached(tmp_path)
    assert t.precompute(copy.deepcopy(frame))[0] == 'written'
    status, path, nbytes = t.precompute(copy.deepcopy(frame))
    assert status == 'skipped' and nbytes == os.path.getsize(path)
    _truncate(path)
    assert t.precompute(copy.deepcopy(frame))[0] == 'refreshed'
    meta = read_cache_entry(path)['meta']
    assert meta['token'] == '00/000000' and meta['num_states'] == 21
    assert osp.isfile(osp.join(t.key_dir, CACHE_META_FILE))


# --------------------------------------------------------------------------- #
# scopes, workers
def test_builds_from_another_scope(tmp_path, frame):
    from mmcv.transforms import Compose
    from mmengine.registry import TRANSFORMS as ROOT_TRANSFORMS
    from mmengine.registry import init_default_scope
    init_default_scope('mmengine')
    t = ROOT_TRANSFORMS.build(
        dict(
            type='sscp.CachedPriors',
            cache_root=str(tmp_path / 'cache'),
            transforms=prior_cfgs(),
            write=True))
    assert isinstance(t, CachedPriors)
    out = Compose([t])(copy.deepcopy(frame))
    np.testing.assert_array_equal(out['prior'],
                                  fresh(prior_cfgs(), frame)['prior'])


class _Frames(torch.utils.data.Dataset):

    def __init__(self, frames, transform):
        self.frames, self.transform = frames, transform

    def __len__(self):
        return len(self.frames)

    def __getitem__(self, i):
        return self.transform(copy.deepcopy(self.frames[i]))['prior']


def test_dataloader_workers_write_then_hit(tmp_path, monkeypatch):
    frames = [
        make_frame(tmp_path / 'data', frame=f'{i:06d}', seed=i)
        for i in range(4)
    ]
    expected = [fresh(prior_cfgs(), f)['prior'] for f in frames]
    t = cached(tmp_path, write=True)

    def load():
        dl = torch.utils.data.DataLoader(
            _Frames(frames, t),
            batch_size=None,
            num_workers=2,
            multiprocessing_context='fork')
        return [np.asarray(p) for p in dl]

    for got, exp in zip(load(), expected):
        np.testing.assert_array_equal(got, exp)
    assert all(osp.isfile(t.entry_path(f)) for f in frames)
    # second epoch: the forked workers inherit this patch, so any miss fails
    for inner in t.transforms:
        monkeypatch.setattr(inner, 'transform', _boom)
    for got, exp in zip(load(), expected):
        np.testing.assert_array_equal(got, exp)
    assert tmp_files(tmp_path / 'cache') == []


# --------------------------------------------------------------------------- #
# argument checks and pipeline helpers
@pytest.mark.parametrize('kwargs,err,match', [
    (dict(
        transforms=[dict(type='LoadLidarScan'),
                    dict(type='BuildPriorTensor')]), TypeError,
     'LoadLidarScan'),
    (dict(transforms=[
        dict(type='BuildPriorTensor'),
        dict(type='RaycastVisibility')
    ]), ValueError, 'last'),
    (dict(transforms=[dict(type='BuildPriorTensor', encoding='onehot')]),
     ValueError, 'index'),
    (dict(
        transforms=[dict(type='BuildPriorTensor', semantic=False)],
        keys=('visibility', )), ValueError, 'RaycastVisibility'),
    (dict(transforms=[dict(type='BuildPriorTensor')],
          keys=('points', )), ValueError, 'points'),
    (dict(transforms=[dict(type='BuildPriorTensor')],
          on_stale='ignore'), ValueError, 'on_stale'),
    (dict(transforms=[]), ValueError, 'empty'),
])
def test_bad_arguments_are_explained(tmp_path, kwargs, err, match):
    with pytest.raises(err, match=match):
        CachedPriors(cache_root=str(tmp_path), **kwargs)


def test_missing_points_are_named(tmp_path, frame):
    t = cached(tmp_path)
    with pytest.raises(KeyError, match="no 'points'"):
        t({k: v for k, v in frame.items() if k != 'points'})


def test_diff_specs_names_nested_fields():
    old = dict(
        settings=dict(transforms=[dict(delta=0.2), dict(a=1)]),
        inputs=dict(x=1))
    new = dict(
        settings=dict(transforms=[dict(delta=0.3), dict(a=1)]),
        inputs=dict(x=1, y=2))
    assert diff_specs(old, new) == [
        'inputs.y: (absent) -> 2', 'settings.transforms[0].delta: 0.2 -> 0.3'
    ]
    assert diff_specs(old, copy.deepcopy(old)) == []


# --------------------------------------------------------------------------- #
def test_real_frame_roundtrip(tmp_path, real_root):
    from sscp_plugin.datasets import SemanticKittiSSCDataset
    cfgs = [
        dict(type='LoadPseudoLabels', source='gt'),
        dict(type='RaycastVisibility', delta=0.2, safety_margin=5),
        dict(type='BuildPriorTensor')
    ]
    ds = SemanticKittiSSCDataset(
        data_root=real_root,
        sequences=['00'],
        z_offset=1,
        max_frames=1,
        pipeline=[dict(type='LoadLidarScan')])
    results = ds[0]
    t = cached(tmp_path, cfgs)
    status, path, nbytes = t.precompute(copy.deepcopy(results))
    assert status == 'written'
    assert osp.basename(path).startswith('000000-')
    out = t(copy.deepcopy(results))
    assert t.stats['hit'] == 1
    np.testing.assert_array_equal(out['prior'], fresh(cfgs, results)['prior'])
    assert read_cache_entry(path)['meta']['source']['z_offset'] == 1
    assert nbytes < 2**21 // 8  # far below the 2 MiB raw grid


def test_release_variant_has_its_own_settings_key():
    """The release's ray cast and coding are part of the key; our default
    coding adds no field, so keys made before it existed stay valid."""
    from sscp_plugin.datasets.transforms import (BuildPriorTensor,
                                                 RaycastVisibility)
    spec = cached_priors.transform_spec
    assert 'coding' not in spec(BuildPriorTensor())
    assert spec(BuildPriorTensor(coding='release'))['coding'] == 'release'
    assert spec(RaycastVisibility(mode='release'))['mode'] == 'release'
    keys = {
        cached_priors.spec_key(cached_priors.prior_settings_spec(ts))
        for ts in (
            [RaycastVisibility(), BuildPriorTensor()],
            [RaycastVisibility(mode='release'),
             BuildPriorTensor()], [
                 RaycastVisibility(mode='release'),
                 BuildPriorTensor(coding='release')
             ])
    }
    assert len(keys) == 3

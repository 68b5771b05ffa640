"""sscp_plugin.study.spec: study files, row validation, seed sweeps, row
plans (merged configs) and the demo study files."""
import os.path as osp

import pytest

from sscp_plugin.study.spec import (StudyRow, StudySpecError,
                                    config_fingerprint, expected_final_step,
                                    load_study, parse_study, plan_row)
from tests.test_study.helpers import toy_plan


def _study(cfg_file, **over):
    study = dict(
        name='s',
        rows=[
            dict(
                backbone='B',
                variant='baseline',
                baseline=True,
                config=cfg_file),
            dict(backbone='B', variant='+sem', config=cfg_file, name='b_sem')
        ])
    study.update(over)
    return study


def test_parse_study_defaults(cfg_file, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    spec = parse_study(_study(cfg_file))
    assert spec.work_root == str(tmp_path / 'work_dirs' / 'study_s')
    assert spec.out_dir == spec.work_root
    assert spec.title == 'Study: s'
    assert [r.name for r in spec.rows] == ['a_cfg', 'b_sem']
    assert spec.rows[0].work_dir == osp.join(spec.work_root, 'a_cfg')
    assert spec.rows[0].baseline and not spec.rows[1].baseline
    assert (spec.teaser_metric, spec.teaser_variants) == ('mIoU', 'each')
    # a baseline row may omit its variant name
    study = _study(cfg_file)
    del study['rows'][0]['variant']
    assert parse_study(study).rows[0].variant == 'baseline'


@pytest.mark.parametrize('change, match', [
    (lambda s: s.update(rowz=[]), r"unknown key\(s\) \['rowz'\]"),
    (lambda s: s['rows'][1].update(cfg_option={}),
     r"rows\[1\] \(B / \+sem\): unknown key\(s\) \['cfg_option'\]"),
    (lambda s: s['rows'][1].update(config='nope/missing.py'),
     r"config file 'nope/missing.py' not found"),
    (lambda s: s['rows'][0].update(baseline=False),
     r"backbone 'B' has no baseline row"),
    (lambda s: s['rows'][1].update(baseline=True),
     r"backbone 'B' has 2 baseline rows"),
    (lambda s: s['rows'][1].pop('name'), r'same work dir'),
    (lambda s: s['rows'][1].update(variant='baseline'),
     r'same backbone/variant'),
    (lambda s: s.update(teaser=dict(metric='PQ')), r"'mIoU' or 'IoU'"),
    (lambda s: s.update(train_args=['--work-dir=x']), r'set by the study'),
    (lambda s: s['rows'][1].update(cfg_options=[1]), r'must be a dict'),
    (lambda s: s.update(rows=[]), r'non-empty list'),
    (lambda s: s.pop('name'), r'missing key `name`'),
    (lambda s: s['rows'][1].pop('variant'), r'missing key `variant`'),
    (lambda s: s['rows'][1].update(name='configs'), r"'configs' is taken"),
    (lambda s: s['rows'][1].update(name='a/b'), r'plain directory name'),
])
def test_parse_study_errors(cfg_file, change, match):
    study = _study(cfg_file)
    change(study)
    with pytest.raises(StudySpecError, match=match):
        parse_study(study)


def test_load_study_file(tmp_path, cfg_file, monkeypatch):
    monkeypatch.chdir(tmp_path)
    study = tmp_path / 'cfgs' / 'study_x.py'
    # configs relative to the study file are found too
    study.write_text("study = dict(name='x', work_root='wr', rows=[dict("
                     "backbone='B', baseline=True, config='a_cfg.py')])\n")
    spec = load_study(str(study))
    assert spec.rows[0].config == cfg_file
    assert spec.work_root == str(tmp_path / 'wr')
    assert spec.source == str(study)
    assert load_study(str(study), work_root='o', out_dir='p').out_dir == \
        str(tmp_path / 'p')
    with pytest.raises(StudySpecError, match='not found'):
        load_study(str(tmp_path / 'nope.py'))
    (tmp_path / 'empty.py').write_text('x = 1\n')
    with pytest.raises(StudySpecError, match='no top-level `study'):
        load_study(str(tmp_path / 'empty.py'))
    (tmp_path / 'bad.py').write_text('study = dict(\n')
    with pytest.raises(StudySpecError, match='cannot be read'):
        load_study(str(tmp_path / 'bad.py'))


def test_expected_final_step_and_fingerprint():
    assert expected_final_step(dict(train_cfg=dict(max_epochs=40))) == 40
    assert expected_final_step(
        dict(
            train_cfg=dict(type='IterBasedTrainLoop', max_iters=500),
            default_hooks=dict(logger=dict(log_metric_by_epoch=False)))) == 500
    # iteration loop, metrics logged by epoch: not derivable
    assert expected_final_step(dict(train_cfg=dict(max_iters=500))) is None
    a = config_fingerprint(dict(a=1, b=dict(c=(1, 2))))
    assert a == config_fingerprint(dict(b=dict(c=[1, 2]), a=1))
    assert a != config_fingerprint(dict(a=1, b=dict(c=[1, 3])))


def test_plan_row_errors(toy_run, tmp_path):
    bad = tmp_path / 'noval.py'
    bad.write_text(f"_base_ = [{toy_run['config']!r}]\nval_cfg = None\n")
    with pytest.raises(StudySpecError, match=r"no \['val_cfg'\]"):
        toy_plan(str(bad), str(tmp_path / 'wd'))
    broken = tmp_path / 'broken.py'
    broken.write_text("_base_ = ['does_not_exist.py']\n")
    with pytest.raises(StudySpecError, match='cannot load the config'):
        toy_plan(str(broken), str(tmp_path / 'wd'))


def test_demo_study_file_is_valid(monkeypatch):
    repo = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
    monkeypatch.chdir(repo)
    spec = load_study(osp.join('configs', 'studies', 'study_demo.py'))
    assert spec.work_root == osp.join(repo, 'work_dirs', 'study_demo')
    assert spec.seeds == [0, 1, 2] and len(spec.rows) == 7 * 3
    backbones = {r.backbone for r in spec.rows}
    assert all(
        sum(r.baseline for r in spec.rows if r.backbone == b) == 3
        for b in backbones)
    main_job = 'configs/demo/lmscnet-ss_prior_demo.py'
    for row in spec.rows:
        plan = plan_row(spec, row)
        assert plan.final_step == plan.cfg.train_cfg.max_epochs
        assert plan.cfg.randomness.seed == row.seed
        assert (plan.cfg.model.num_states == 2) == row.baseline
        # every row has the main job's schedule and model (its own config or
        # the main job's with one coding option)
        assert plan.cfg.train_cfg.max_epochs == 90
        assert plan.cfg.model.type == 'LMSCNetSS'
        # the demo's documented deviation: PyTorch's default init everywhere
        assert plan.cfg.model.init_cfg == {}
        if 'literal one-hot' in row.variant:
            assert row.config.endswith(main_job)
            assert plan.options == {
                'model.unknown_as_zero': False,
                'model.shared_occupancy': False,
                'randomness.seed': row.seed
            }
        else:  # the configs run as they are, only the seed set
            assert plan.options == {'randomness.seed': row.seed}


def test_parse_seed_sweep_expands_rows(cfg_file, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    study = _study(cfg_file, seeds=[3, 0])
    study['rows'][1]['cfg_options'] = {'model.x': 1}
    study['rows'].append(
        dict(
            backbone='B',
            variant='+vis',
            config=cfg_file,
            work_dir='elsewhere/vis'))
    spec = parse_study(study)
    assert spec.seeds == [3, 0]
    # seed-major: the runs of one seed together
    assert [(r.variant, r.seed)
            for r in spec.rows] == [('baseline', 3), ('+sem', 3), ('+vis', 3),
                                    ('baseline', 0), ('+sem', 0), ('+vis', 0)]
    assert [r.name for r in spec.rows[:2]] == ['a_cfg_seed3', 'b_sem_seed3']
    assert spec.rows[1].work_dir == osp.join(spec.work_root, 'b_sem_seed3')
    assert spec.rows[2].work_dir == str(tmp_path / 'elsewhere' / 'vis' /
                                        'seed3')
    assert spec.rows[4].cfg_options == {'model.x': 1, 'randomness.seed': 0}
    assert spec.rows[4].label == 'B / +sem / seed 0'
    # without seeds nothing changes
    assert parse_study(_study(cfg_file)).rows[0].seed is None


@pytest.mark.parametrize('change, match', [
    (lambda s: s.update(seeds=[]), r'seeds must be a non-empty list'),
    (lambda s: s.update(seeds=5), r'seeds must be a non-empty list'),
    (lambda s: s.update(seeds=[0, -1]), r'non-negative ints'),
    (lambda s: s.update(seeds=[True]), r'non-negative ints'),
    (lambda s: s.update(seeds=[1, 2, 1]), r'repeated seeds'),
    (lambda s: s.update(seeds=[0], cfg_options={'randomness.seed': 2}),
     r'both set the seed'),
    (lambda s: (s.update(seeds=[0]), s['rows'][1].update(
        cfg_options={'randomness.seed': 2})),
     r"rows\[1\] \(B / \+sem\): cfg_options set 'randomness.seed'"),
])
def test_parse_seed_sweep_errors(cfg_file, change, match):
    study = _study(cfg_file)
    change(study)
    with pytest.raises(StudySpecError, match=match):
        parse_study(study)


def test_study_row_validates_and_names_the_spec_file(tmp_path, cfg_file):
    row = StudyRow('B', '+sem', cfg_file, cfg_options=None, name=None)
    assert (row.cfg_options, row.name, row.label) == ({}, '', 'B / +sem')
    with pytest.raises(
            StudySpecError,
            match=r'study row.baseline must be '
            r"True or False, got 'yes'"):
        StudyRow('B', '+sem', cfg_file, baseline='yes')
    with pytest.raises(StudySpecError, match=r'seed must be a non-negative'):
        StudyRow('B', '+sem', cfg_file, seed=-1)
    # a typo in a study file: the message names the file, the row, the key
    # and the likely intended key; `seed` is set by sweeps, not by the file
    study = tmp_path / 'study_typo.py'
    study.write_text(f"study = dict(name='x', rows=[dict(backbone='B', "
                     f"baseline=True, config={cfg_file!r}, workdir='w', "
                     f"seed=1)])\n")
    with pytest.raises(StudySpecError) as e:
        load_study(str(study))
    msg = str(e.value)
    assert msg.startswith(f'study ({study}).rows[0] (B / ?): unknown key(s) '
                          "['seed', 'workdir'] (did you mean 'work_dir'?)")
    assert "allowed: ['backbone', 'variant', 'config'" in msg

"""Fixtures of the study tests: a real toy training run (shared by the
whole session: it costs a tools/train.py run) and a study whose rows run a
stand-in training script that reuses it."""
import os
import os.path as osp
import re

import pytest

from sscp_plugin.study.collect import find_train_runs
from sscp_plugin.study.run import run_study
from sscp_plugin.study.spec import parse_study
from tests.helpers.toy_plugin import run_tool, write_toy_files
from tests.test_study.helpers import FAKE_TRAIN, TOY_OPTS


@pytest.fixture
def cfg_file(tmp_path):
    """Any existing file works as a config for parse_study."""
    path = tmp_path / 'cfgs' / 'a_cfg.py'
    path.parent.mkdir()
    path.write_text('x = 1\n')
    return str(path)


@pytest.fixture(scope='session')
def toy_run(tmp_path_factory):
    """tools/train.py on the toy config: 2 epochs of 1 iteration, a
    validation after each (what the Runner really writes)."""
    toy_dir = str(tmp_path_factory.mktemp('toy'))
    config = write_toy_files(toy_dir)
    work_dir = osp.join(toy_dir, 'wd')
    out = run_tool(
        ['train.py', config, '--work-dir', work_dir, '--cfg-options'] +
        [f'{k}={v}' for k, v in TOY_OPTS.items()], toy_dir, toy_dir)
    # the metric's own log table (another channel than scalars.json)
    mious = [
        float(m)
        for m in re.findall(r'^\| mIoU\s+\|\s+([0-9.]+) \|', out, flags=re.M)
    ]
    assert len(mious) == 2, out[-3000:]
    return dict(
        config=config,
        work_dir=work_dir,
        out=out,
        mious=mious,
        toy_dir=toy_dir)


@pytest.fixture
def fake_study(toy_run, tmp_path):
    script = tmp_path / 'fake_train.py'
    script.write_text(FAKE_TRAIN)
    calls = tmp_path / 'calls.txt'
    calls.write_text('')
    env = dict(
        os.environ,
        FAKE_CALLS=str(calls),
        FAKE_RUN_SRC=find_train_runs(toy_run['work_dir'])[0])
    spec = parse_study(
        dict(
            name='fake',
            work_root=str(tmp_path / 'wr'),
            cfg_options=TOY_OPTS,
            rows=[
                dict(
                    backbone='Toy',
                    variant='baseline',
                    baseline=True,
                    config=toy_run['config']),
                dict(
                    backbone='Toy',
                    variant='broken',
                    name='broken',
                    config=toy_run['config'],
                    cfg_options={'model.type': 'BROKEN'})
            ]))
    messages = []

    def run(**kw):
        kw.setdefault('heartbeat', 0)
        messages.clear()
        return run_study(spec, str(script), env=env, log=messages.append, **kw)

    def called():
        names = calls.read_text().split()
        calls.write_text('')
        return names

    return dict(
        spec=spec,
        run=run,
        called=called,
        messages=messages,
        env=env,
        root=tmp_path / 'wr')

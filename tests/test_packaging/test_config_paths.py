"""Config paths of the command-line tools (:mod:`sscp_plugin.cli.configs`):
a path that exists is used as given; otherwise it is looked up in the
project's config tree (``sscp_plugin/.mim/configs`` of a wheel, the
checkout's ``configs/`` here), with or without a leading ``configs/``."""
import os.path as osp
import sys

import pytest

from sscp_plugin.cli import configs as cli_configs

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
DEMO = 'demo/lmscnet-ss_prior_demo.py'


def test_config_root_is_the_checkout_tree():
    # the tests run on an editable install / checkout: no .mim copy
    assert cli_configs.config_root() == osp.join(REPO, 'configs')


def test_existing_path_is_used_as_given(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / 'demo').mkdir()
    own = tmp_path / DEMO
    own.write_text('x = 1\n')
    # a file of the current directory wins over the packaged one
    assert cli_configs.resolve_config(DEMO) == DEMO
    assert cli_configs.resolve_config(str(own)) == str(own)


@pytest.mark.parametrize('name',
                         [DEMO, 'configs/' + DEMO, './configs/' + DEMO])
def test_missing_path_resolves_to_the_config_tree(name, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    logged = []
    monkeypatch.setattr(cli_configs, 'print_log',
                        lambda msg, **kw: logged.append(msg))
    found = cli_configs.resolve_config(name)
    assert found == osp.join(REPO, 'configs', DEMO)
    assert len(logged) == 1 and found in logged[0]  # says which file


def test_missing_everywhere_names_the_places_tried(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(FileNotFoundError) as info:
        cli_configs.resolve_config('demo/no_such_config.py')
    assert str(tmp_path) in str(info.value)
    assert osp.join(REPO, 'configs', 'demo') in str(info.value)
    with pytest.raises(FileNotFoundError):
        cli_configs.resolve_config('/no/such/abs/config.py')


def test_train_tool_loads_a_tree_config_from_elsewhere(tmp_path, monkeypatch):
    from sscp_plugin.cli import train
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv('LOCAL_RANK', '0')
    cfg = train.setup_cfg(train.parse_args(['configs/' + DEMO]))
    assert cfg.filename == osp.join(REPO, 'configs', DEMO)
    # the work dir still follows the config's name, in the current dir
    assert cfg.work_dir == osp.join('./work_dirs', 'lmscnet-ss_prior_demo')


def test_config_path_command(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert cli_configs.main([]) == 0
    assert capsys.readouterr().out.strip() == osp.join(REPO, 'configs')
    assert cli_configs.main([DEMO, 'demo/nope.py']) == 1
    out = capsys.readouterr().out.splitlines()
    assert out[0] == osp.join(REPO, 'configs', DEMO)
    assert 'not found' in out[1]


@pytest.mark.parametrize('tool', ['train.py', 'test.py'])
def test_tools_name_a_missing_config_in_one_line(tool, tmp_path):
    """No traceback: the error line names the config and where it looked."""
    from tests.helpers.tool_server import run_script
    argv = [sys.executable, osp.join(REPO, 'tools', tool), 'no_such.py']
    if tool == 'test.py':
        argv.append('x.pth')
    proc = run_script(argv, cwd=str(tmp_path))
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert 'Traceback' not in proc.stderr
    assert proc.stderr.strip().splitlines()[-1] == (
        "error: config 'no_such.py' not found; looked for "
        f"{tmp_path / 'no_such.py'}, {osp.join(REPO, 'configs', 'no_such.py')}"
    )

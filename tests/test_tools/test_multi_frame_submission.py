"""``tools/test.py --submission-dir`` refuses a config whose test pipeline
reads past scans (the benchmark rule is one scan per prediction) unless
``--allow-multi-frame`` says so."""
import pytest
from mmengine.config import Config


def _cfg(steps):
    return Config(dict(test_dataloader=dict(dataset=dict(pipeline=steps))))


SINGLE = [dict(type='LoadLidarScan'), dict(type='RaycastVisibility')]
MULTI = [
    dict(type='LoadLidarScan'),
    dict(type='sscp.RaycastVisibilityMultiFrame', num_past=4, stride=1)
]
CACHED = [
    dict(
        type='CachedPriors',
        transforms=[dict(type='RaycastVisibilityMultiFrame', num_past=2)])
]


def test_multi_frame_steps_found_also_inside_a_cache():
    from sscp_plugin.cli.test import multi_frame_steps
    assert multi_frame_steps(_cfg(SINGLE)) == []
    assert multi_frame_steps(
        _cfg(MULTI)) == ['RaycastVisibilityMultiFrame(num_past=4)']
    assert multi_frame_steps(
        _cfg(CACHED)) == ['RaycastVisibilityMultiFrame(num_past=2)']
    # K = 0 reads no past scan: a single-frame prior
    zero = [dict(type='RaycastVisibilityMultiFrame', num_past=0)]
    assert multi_frame_steps(_cfg(zero)) == []


def test_submission_from_multi_frame_config_needs_the_flag():
    from sscp_plugin.cli.test import check_single_frame_submission
    from sscp_plugin.evaluation.submission import SubmissionError
    check_single_frame_submission(_cfg(SINGLE))
    with pytest.raises(SubmissionError) as e:
        check_single_frame_submission(_cfg(MULTI))
    assert 'one scan per prediction' in str(e.value)
    assert '--allow-multi-frame' in str(e.value)
    check_single_frame_submission(_cfg(MULTI), allow=True)


def test_cli_refuses_before_running(tmp_path, capsys, monkeypatch):
    import sys

    from sscp_plugin.cli import test as cli
    cfg_path = tmp_path / 'mf.py'
    cfg_path.write_text('test_dataloader = dict(dataset=dict(pipeline=[dict('
                        "type='RaycastVisibilityMultiFrame', num_past=4)]))\n")

    def no_runner(cfg):
        raise AssertionError('the runner must not be built')

    monkeypatch.setattr(cli, 'build_runner', no_runner)
    monkeypatch.setattr(sys, 'argv', [
        'sscp-test',
        str(cfg_path), 'ck.pth', '--submission-dir',
        str(tmp_path / 'sub'), '--work-dir',
        str(tmp_path / 'w')
    ])
    assert cli.console_main() == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith('error: the config builds a '
                                               'multi-frame prior')

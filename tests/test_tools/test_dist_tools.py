"""tools/dist_train.sh / dist_test.sh: a real 2-process torchrun run on CPU
(gloo, via sscp_plugin.utils.setup_cpu_distributed) gives exactly the metrics
of a single-process run: the padded sample of the distributed sampler is
not counted twice."""
import re
import subprocess

import pytest
import torch

from tests.helpers.toy_plugin import TOOLS, run_tool, write_toy_files

METRICS_RE = re.compile(r'Epoch\(test\).*?IoU: ([\d.]+)\s+Precision: ([\d.]+)'
                        r'\s+Recall: ([\d.]+)\s+mIoU: ([\d.]+)')


def _metrics(out):
    found = METRICS_RE.findall(out)
    assert found, out[-3000:]
    return [float(v) for v in found[-1]]


def test_usage_without_arguments():
    for script in ('dist_train.sh', 'dist_test.sh'):
        proc = subprocess.run(['bash', f'{TOOLS}/{script}'],
                              capture_output=True,
                              text=True)
        assert proc.returncode == 2 and 'usage' in proc.stderr


def test_dist_test_equals_single_process(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(tmp_path))
    cfg = write_toy_files(tmp_path)
    import toy_sscp_plugin  # written above
    torch.manual_seed(0)
    ckpt = tmp_path / 'toy.pth'
    torch.save(
        dict(
            state_dict=toy_sscp_plugin.ToySSCModel().state_dict(),
            meta=dict()), ckpt)
    # 3 val samples, batch 2: rank 1 gets a padded copy of sample 0
    single = run_tool(['test.py', cfg, str(ckpt)], tmp_path, str(tmp_path))
    dist = run_tool(['dist_test.sh', cfg, str(ckpt), '2'],
                    tmp_path,
                    str(tmp_path),
                    env=dict(PORT='29637'))
    if not torch.cuda.is_available():
        assert 'distributed run on CPU with gloo (rank 0/2)' in dist
    assert 'SSC results over 3 samples' in single
    assert 'SSC results over 3 samples' in dist
    assert _metrics(dist) == pytest.approx(_metrics(single), abs=1e-4)

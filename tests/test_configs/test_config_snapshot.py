"""Every config resolves to exactly what it resolved to before the configs
were reorganised (``tests/test_configs/config_digests.json``).

A deliberate change of a config's content regenerates the digests with
``python tests/test_configs/config_snapshot.py --write`` in the same commit.
"""
import json
import os.path as osp

import pytest

from .config_snapshot import DIGESTS, REPO, canonical, digest, leaf_configs

with open(DIGESTS, encoding='utf-8') as _f:
    EXPECTED = json.load(_f)


def test_the_snapshot_covers_exactly_the_configs_on_disk():
    assert sorted(EXPECTED) == leaf_configs()


@pytest.mark.parametrize('rel', sorted(EXPECTED))
def test_config_resolves_as_recorded(rel, tmp_path):
    path = osp.join(REPO, rel)
    got = digest(path)
    if got != EXPECTED[rel]:
        dump = tmp_path / (osp.basename(rel) + '.json')
        dump.write_text(canonical(path))
        pytest.fail(f'{rel} now resolves to something else (digest {got[:12]}'
                    f', recorded {EXPECTED[rel][:12]}); its canonical dump '
                    f'is at {dump}: compare with `config_snapshot.py --dump` '
                    'run on the commit that recorded the digest')


def test_the_digest_sees_a_changed_value(tmp_path):
    """The digest is a function of the values, not only of the keys."""
    rel = 'configs/demo/lmscnet-ss_prior_demo.py'
    base = tmp_path / 'a.py'
    base.write_text(f"_base_ = ['{osp.join(REPO, rel)}']\n")
    bumped = tmp_path / 'b.py'
    bumped.write_text(f"_base_ = ['{osp.join(REPO, rel)}']\n"
                      'optim_wrapper = dict(optimizer=dict(lr=2.0001e-3))\n')
    assert digest(str(base)) == EXPECTED[rel]
    assert digest(str(bumped)) != EXPECTED[rel]

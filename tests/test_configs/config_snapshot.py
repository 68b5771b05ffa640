"""Canonical form and digest of what a config runs (the redesign's safety net).

``python tests/test_configs/config_snapshot.py --write`` regenerates
``tests/test_configs/config_digests.json`` after a *deliberate* change of
what a config resolves to; ``--dump DIR`` writes every config's canonical
JSON, so two trees can be compared with ``diff -r``.
"""
import argparse
import glob
import hashlib
import json
import os
import os.path as osp

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
DIGESTS = osp.join(osp.dirname(osp.abspath(__file__)), 'config_digests.json')


def leaf_configs(repo: str = REPO) -> list:
    """Every config under ``configs/`` that is not a base, relative to repo."""
    paths = glob.glob(osp.join(repo, 'configs', '**', '*.py'), recursive=True)
    return sorted(
        osp.relpath(p, repo).replace(os.sep, '/') for p in paths
        if '_base_' not in osp.relpath(p, repo).split(os.sep))


def expand(cfg: dict) -> dict:
    """``cfg`` with each dataloader's dataset as it runs: its prior stage
    expanded into one ``pipeline`` by the function the dataset uses
    (:func:`~sscp_plugin.datasets.prior_stage.runnable_dataset_cfg`)."""
    from sscp_plugin.datasets.prior_stage import runnable_dataset_cfg
    out = dict(cfg)
    for key, loader in out.items():
        if key.endswith('_dataloader') and isinstance(
                loader, dict) and isinstance(loader.get('dataset'), dict):
            out[key] = dict(
                loader, dataset=runnable_dataset_cfg(loader['dataset']))
    return out


def load_expanded(path: str):
    """``Config.fromfile(path)`` with its datasets :func:`expand` ed."""
    from mmengine.config import Config
    return Config(expand(Config.fromfile(path).to_dict()), filename=path)


def runs(cfg: dict) -> dict:
    """What a resolved config runs: :func:`expand` ed, without the top-level
    ``*_pipeline`` variables (only the dataloaders run: a pipeline variable
    no dataloader reads runs nowhere)."""
    return {
        k: v
        for k, v in expand(cfg).items() if not k.endswith('_pipeline')
    }


def canonical(path: str) -> str:
    """:func:`runs` of ``Config.fromfile(path).to_dict()`` as sorted,
    indented JSON."""
    from mmengine.config import Config
    cfg = runs(Config.fromfile(path).to_dict())
    return json.dumps(cfg, sort_keys=True, indent=1, default=repr)


def digest(path: str) -> str:
    return hashlib.sha256(canonical(path).encode('utf-8')).hexdigest()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        '--write',
        action='store_true',
        help=f'rewrite {osp.relpath(DIGESTS, REPO)}')
    parser.add_argument(
        '--dump',
        metavar='DIR',
        help='write each config\'s canonical JSON under DIR')
    args = parser.parse_args()
    configs = leaf_configs()
    if args.dump:
        for rel in configs:
            out = osp.join(args.dump, rel + '.json')
            os.makedirs(osp.dirname(out), exist_ok=True)
            with open(out, 'w', encoding='utf-8') as f:
                f.write(canonical(osp.join(REPO, rel)) + '\n')
    if args.write:
        table = {rel: digest(osp.join(REPO, rel)) for rel in configs}
        with open(DIGESTS, 'w', encoding='utf-8') as f:
            json.dump(table, f, indent=1, sort_keys=True)
            f.write('\n')
    print(f'{len(configs)} configs')


if __name__ == '__main__':
    main()

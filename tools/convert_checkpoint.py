"""Convert a released SSC-Priors checkpoint for SemCityAE: ``python
tools/convert_checkpoint.py SRC DST [--config CONFIG]``.

``SRC`` is a release ``.pt`` (``{'model', 'epoch', 'config'}``, optionally
train.py's optimizer / scheduler entries, which are dropped); ``DST`` an
mmengine checkpoint (``state_dict`` + ``meta`` with the release's epoch,
semantics, visibility and the sha256 of ``SRC``), written atomically. With
``--config`` the weights are checked against that config's model and its
test (or val) pipeline's priors; without, against ``SemCityAE(
**RELEASE_MODEL_OPTIONS)``. ``tools/test.py`` also takes ``SRC`` directly.
"""
import argparse
import sys
from typing import List, Optional

from sscp_plugin.cli.configs import resolve_config
from sscp_plugin.engine import convert_release_checkpoint
from sscp_plugin.utils import CheckpointLoadError


def parse_args(argv: Optional[List[str]] = None) -> argparse.Namespace:
    """Parse the command line (``argv`` defaults to ``sys.argv[1:]``)."""
    parser = argparse.ArgumentParser(
        description='Convert a released SSC-Priors SemCity-AE checkpoint '
        'into an mmengine checkpoint of SemCityAE')
    parser.add_argument('src', help='released .pt (model, epoch, config)')
    parser.add_argument('dst', help='output .pth (state_dict, meta)')
    parser.add_argument(
        '--config',
        help='check against this config\'s model and test/val pipeline '
        '(default: the release options of SemCityAE)')
    return parser.parse_args(argv)


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point; 0 on success, 1 with a one-line reason on stderr."""
    args = parse_args(argv)
    config = resolve_config(args.config) if args.config else None
    try:
        meta = convert_release_checkpoint(args.src, args.dst, config)
    except CheckpointLoadError as e:
        print(f'error: {e}', file=sys.stderr)
        return 1
    release = meta['ssc_priors_release']
    print(f"{args.dst}: epoch {release['epoch']}, semantics="
          f"{release['semantics']!r}, visibility={release['visibility']!r}, "
          f"from {release['source']} (sha256 {release['source_sha256']})")
    return 0


if __name__ == '__main__':
    sys.exit(main())

"""Generate the built-in synthetic demo dataset (SemanticKITTI format).

Usage::

    python tools/make_demo_data.py data/sscp_demo
    python tools/make_demo_data.py data/sscp_demo --seed 1 --frames-train 8 \
        --frames-val 4 --azimuth-steps 1024 --segmentor-miou 0.6

Writes ``OUT_ROOT/sequences/{00,08}/`` (train / val) with scans, point
labels, emulated segmentor predictions, voxel files, poses and calibration,
and ``OUT_ROOT/demo_meta.json`` last. Prints the sanity figures. See
:mod:`sscp_plugin.demo`.
"""
import argparse
import sys
from typing import List, Optional


def parse_args(argv: Optional[List[str]] = None) -> argparse.Namespace:
    """Command-line arguments."""
    p = argparse.ArgumentParser(
        description='Generate the synthetic SemanticKITTI-format demo data.')
    p.add_argument(
        'out_root', help='output root (gets sequences/ and '
        'demo_meta.json)')
    p.add_argument('--seed', type=int, default=0, help='master seed')
    p.add_argument(
        '--frames-train',
        type=int,
        default=24,
        help='frames with voxel files in train sequence 00')
    p.add_argument(
        '--frames-val',
        type=int,
        default=8,
        help='frames with voxel files in val sequence 08 '
        '(0: no val sequence)')
    p.add_argument(
        '--frame-stride',
        type=int,
        default=5,
        help='voxel files every N frames (5 like the release)')
    p.add_argument(
        '--azimuth-steps',
        type=int,
        default=2048,
        help='lidar firings per revolution (2048 = full '
        'resolution, ~120k points; lower is faster)')
    p.add_argument(
        '--segmentor-miou',
        type=float,
        default=0.70,
        help='target point mIoU of the emulated segmentor')
    p.add_argument(
        '--write-all-scans',
        action='store_true',
        help='also write scans of frames without voxel files')
    p.add_argument(
        '--overwrite',
        action='store_true',
        help='write into a non-empty directory that is not a '
        'demo tree (its sequences/ is replaced)')
    p.add_argument(
        '--no-progress', action='store_true', help='no progress bar')
    return p.parse_args(argv)


def format_stats(stats: dict) -> str:
    """Human-readable sanity figures."""
    pps = stats['points_per_scan']
    seg = stats['segmentor']
    lines = [
        f'frames with voxels      : {stats["frames_with_voxels"]}',
        f'points per scan         : mean {pps["mean"]:.0f}, min {pps["min"]}, '
        f'max {pps["max"]}',
        'valid voxels occupied   : '
        f'{stats["valid_voxels_occupied_fraction"]:.4f}',
        'input voxels occupied   : '
        f'{stats["input_voxels_occupied_fraction"]:.4f}',
        f'voxels invalid          : {stats["invalid_fraction"]:.4f}',
        f'voxels occluded         : {stats["occluded_fraction"]:.4f}',
        f'return/voxel agreement  : {stats["return_voxel_agreement"]:.4f}',
        f'GT classes ({stats["num_gt_classes"]:2d})         : ' +
        ', '.join(stats['gt_classes']),
        f'segmentor point mIoU    : {seg["miou"]:.4f} (target '
        f'{seg["target_miou"]:.2f}; per sequence ' +
        ', '.join(f'{k}: {v:.3f}'
                  for k, v in seg['miou_per_sequence'].items()) + ')',
        'class histogram (valid voxels | points):',
    ]
    vox, pts = stats['voxel_class_hist'], stats['point_class_hist']
    for name in vox:
        pname = 'unlabeled' if name == 'empty' else name
        lines.append(f'  {name:15s} {vox[name]:10d} | {pts.get(pname, 0):10d}')
    if 'seconds' in stats:
        lines.append(f'generation time         : {stats["seconds"]:.1f} s')
    return '\n'.join(lines)


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point; returns the exit status."""
    args = parse_args(argv)
    from sscp_plugin.demo import generate_demo_dataset
    sequences = {'00': args.frames_train}
    if args.frames_val > 0:
        sequences['08'] = args.frames_val
    try:
        stats = generate_demo_dataset(
            args.out_root,
            seed=args.seed,
            sequences=sequences,
            frame_stride=args.frame_stride,
            azimuth_steps=args.azimuth_steps,
            segmentor_miou=args.segmentor_miou,
            write_all_scans=args.write_all_scans,
            progress=not args.no_progress,
            overwrite=args.overwrite)
    except (ValueError, FileExistsError) as e:
        print(f'error: {e}', file=sys.stderr)
        return 2
    print(f'demo data written to {args.out_root}')
    print(format_stats(stats))
    return 0


if __name__ == '__main__':
    sys.exit(main())

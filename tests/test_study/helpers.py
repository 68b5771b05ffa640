"""Shared helpers of the study tests: hand-made results, the toy plan."""
from sscp_plugin.study.collect import StudyResult
from sscp_plugin.study.spec import parse_study, plan_row

TOY_OPTS = {'train_cfg.max_epochs': 2, 'train_dataloader.dataset.num': 2}


def R(backbone, variant, baseline=False, iou=None, miou=None, **kw):
    """A hand-made result (``failed`` when it has no metrics)."""
    metrics = kw.pop('metrics', {})
    if iou is not None:
        metrics['IoU'] = iou
    if miou is not None:
        metrics['mIoU'] = miou
    kw.setdefault('status', 'ok' if metrics else 'failed')
    return StudyResult(backbone, variant, baseline, metrics=metrics, **kw)


HAND = [
    # given out of order: grouping puts each baseline first
    R('LMSCNet-SS', '+sem (WI)', iou=56.86, miou=21.71),
    R('SemCity-AE', 'baseline', True, iou=53.94, miou=16.42),
    R('LMSCNet-SS', 'baseline', True, iou=55.64, miou=16.62),
    R('LMSCNet-SS', '+sem (Mink)', iou=55.12, miou=22.34),
    R('SemCity-AE', '+sem+vis', iou=53.9, miou=25.71),
    R('LMSCNet-SS',
      '+vis',
      status='failed',
      log='wd/x/study_train.log',
      message='tools/train.py exited with code 1'),
]


def sweep():
    """Two seeds of a baseline and a variant; numbers chosen by hand."""
    return [
        R('B',
          'baseline',
          True,
          seed=0,
          metrics=dict(IoU=70.0, mIoU=14.0, IoU_car=50.0)),
        R('B', '+sem', seed=0, metrics=dict(IoU=72.0, mIoU=21.0,
                                            IoU_car=60.0)),
        R('B',
          'baseline',
          True,
          seed=1,
          metrics=dict(IoU=74.0, mIoU=16.0, IoU_car=54.0)),
        R('B', '+sem', seed=1, metrics=dict(IoU=73.0, mIoU=20.0,
                                            IoU_car=40.0)),
    ]


def order_by_seed(runs):
    """Runs in table order: by seed, the baseline first."""
    return sorted(runs, key=lambda r: (r.seed, not r.baseline))


def toy_plan(config, work_dir, options=TOY_OPTS, extra=None):
    """The plan of a one-row study of ``config`` in ``work_dir``."""
    spec = parse_study(
        dict(
            name='t',
            cfg_options=options,
            rows=[
                dict(
                    backbone='Toy',
                    variant='baseline',
                    baseline=True,
                    config=config,
                    work_dir=work_dir)
            ]))
    return plan_row(spec, spec.rows[0], extra)


#: Stand-in for tools/train.py: records the call, fails for BROKEN configs,
#: else copies the real toy run (``FAKE_RUN_SRC``) into the work dir.
FAKE_TRAIN = r'''
import os, shutil, sys, time
config, work_dir = sys.argv[1], sys.argv[sys.argv.index('--work-dir') + 1]
with open(os.environ['FAKE_CALLS'], 'a') as f:
    f.write(os.path.basename(work_dir) + '\n')
print('threads', os.environ.get('OMP_NUM_THREADS'), flush=True)
print('fake train', config, flush=True)
time.sleep(float(os.environ.get('FAKE_SLEEP', '0')))
if 'BROKEN' in open(config).read():
    print('boom', flush=True)
    sys.exit(3)
src = os.environ['FAKE_RUN_SRC']
shutil.copytree(src, os.path.join(work_dir, os.path.basename(src)))
'''

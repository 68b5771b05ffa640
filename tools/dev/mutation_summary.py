"""Sessions of ``tools/dev/mutation.sh`` (cosmic-ray work databases).

Summary: one tab-separated line per session: module key, file, mutants,
selective (left by the selective operator filter), tested (run: the whole
selective set or a seeded sample of it), killed, survived, incompetent,
timeouts / abnormal exits (counted as killed), the score killed / (killed +
survived) in percent and, for a sample, its 95 % Wilson interval.

``--sample N SEED DB``: keep a seeded random sample of N pending mutants, the
others are marked skipped ("Not in the sample"). ``--reopen-survivors SRC
DST``: copy a session with its survivors pending again, so that ``cosmic-ray
exec`` reruns only them (the after-score of new tests).

Usage::

    python tools/dev/mutation_summary.py SESSION.sqlite KEY FILE
    python tools/dev/mutation_summary.py --sample N SEED SESSION.sqlite
    python tools/dev/mutation_summary.py --reopen-survivors SRC DST
"""
import math
import os
import random
import shutil
import sqlite3
import sys
from collections import Counter

FILTERED = 'Filtered operator'  # cr-filter-operators' output
NOT_SAMPLED = 'Not in the sample'


def wilson(k: int, n: int, z: float = 1.96):
    """95 % Wilson score interval of k successes in n trials, in percent."""
    if n == 0:
        return float('nan'), float('nan')
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z /
                         (4 * n * n)) / (1 + z * z / n)
    return 100 * (centre - half), 100 * (centre + half)


def summary(db_path: str, key: str, path: str) -> str:
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import TestOutcome, WorkerOutcome
    counts = Counter()
    with use_db(db_path, WorkDB.Mode.open) as db:
        total = db.num_work_items
        for _, result in db.completed_work_items:
            if result.worker_outcome == WorkerOutcome.SKIPPED:
                counts['filtered' if result.output ==
                       FILTERED else 'not sampled'] += 1
            elif result.worker_outcome in (WorkerOutcome.ABNORMAL,
                                           WorkerOutcome.EXCEPTION):
                counts['timeout'] += 1  # cosmic-ray's timeout is ABNORMAL
            elif result.worker_outcome == WorkerOutcome.NORMAL:
                counts[result.test_outcome] += 1
            else:
                counts['other'] += 1
    killed = counts[TestOutcome.KILLED] + counts['timeout']
    survived = counts[TestOutcome.SURVIVED]
    score = 100.0 * killed / max(1, killed + survived)
    selective = total - counts['filtered']
    interval = ''
    if counts['not sampled']:
        lo, hi = wilson(killed, killed + survived)
        interval = f'{lo:.0f}-{hi:.0f}'
    return '\t'.join(
        str(v) for v in (key, path, total, selective,
                         selective - counts['not sampled'], killed, survived,
                         counts[TestOutcome.INCOMPETENT], counts['timeout'],
                         f'{score:.1f}', interval))


def sample(n: int, seed: int, db_path: str) -> int:
    """Mark all but a seeded sample of ``n`` pending mutants as skipped."""
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import WorkerOutcome, WorkResult
    with use_db(db_path, WorkDB.Mode.open) as db:
        pending = sorted(item.job_id for item in db.pending_work_items)
        keep = set(random.Random(seed).sample(pending, min(n, len(pending))))
        for job_id in pending:
            if job_id not in keep:
                db.set_result(
                    job_id,
                    WorkResult(
                        output=NOT_SAMPLED,
                        worker_outcome=WorkerOutcome.SKIPPED))
    return len(keep)


def reopen_survivors(src: str, dst: str) -> int:
    """Copy session ``src`` to ``dst`` with its survivors pending again."""
    tmp = dst + '.tmp'
    shutil.copyfile(src, tmp)
    with sqlite3.connect(tmp) as con:
        n = con.execute("DELETE FROM work_results WHERE worker_outcome = "
                        "'NORMAL' AND test_outcome = 'SURVIVED'").rowcount
    os.replace(tmp, dst)
    return n


if __name__ == '__main__':
    args = sys.argv[1:]
    if len(args) == 3 and args[0] == '--reopen-survivors':
        n = reopen_survivors(args[1], args[2])
        print(f'{args[2]}: {n} survivors of {args[1]} to rerun')
    elif len(args) == 4 and args[0] == '--sample':
        n = sample(int(args[1]), int(args[2]), args[3])
        print(f'{args[3]}: a sample of {n} mutants (seed {args[2]}) to run')
    elif len(args) == 3:
        print(summary(*args))
    else:
        sys.exit(__doc__)

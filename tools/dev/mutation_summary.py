"""One tab-separated summary line of a cosmic-ray session (for
``tools/dev/mutation.sh``): module key, file, mutants, killed, survived,
incompetent, timeouts / abnormal exits, and the score killed / (killed +
survived) in percent; pending mutants are not counted.

Usage::

    python tools/dev/mutation_summary.py SESSION.sqlite KEY FILE
"""
import sys
from collections import Counter


def summary(db_path: str, key: str, path: str) -> str:
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import TestOutcome, WorkerOutcome
    counts = Counter()
    with use_db(db_path, WorkDB.Mode.open) as db:
        total = db.num_work_items
        for _, result in db.completed_work_items:
            if result.worker_outcome in (WorkerOutcome.ABNORMAL,
                                         WorkerOutcome.EXCEPTION):
                counts['timeout'] += 1  # cosmic-ray's timeout is ABNORMAL
            elif result.worker_outcome == WorkerOutcome.NORMAL:
                counts[result.test_outcome] += 1
            else:
                counts['other'] += 1
    killed = counts[TestOutcome.KILLED] + counts['timeout']
    survived = counts[TestOutcome.SURVIVED]
    score = 100.0 * killed / max(1, killed + survived)
    return '\t'.join(
        str(v) for v in (key, path, total, killed, survived,
                         counts[TestOutcome.INCOMPETENT], counts['timeout'],
                         f'{score:.1f}'))


if __name__ == '__main__':
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    print(summary(*sys.argv[1:]))

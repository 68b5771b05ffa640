"""Submission check and zip: the benchmark server's rules on tiny trees.

The rules (PRBonn/semantic-kitti-api ``validate_submission.py --task
completion``): entries ``sequences/XX/predictions/NNNNNN.label`` at the zip
root with explicit directory entries, one per ``voxels/NNNNNN.bin``,
256 * 256 * 32 uint16 values each, nothing else but ``description.txt``.
"""
import os
import sys
import zipfile

import numpy as np
import pytest

from sscp_plugin.cli import check_submission as check_cli
from sscp_plugin.evaluation.submission import (SubmissionError,
                                               check_submission,
                                               write_submission_zip)
from tests.helpers.tool_server import run_script

NBYTES = 256 * 256 * 32 * 2  # what the server wants per frame: 4,194,304
RAW_IDS = (0, 10, 40, 48, 50, 70, 72, 81)  # some of learning_map_inv's
FRAMES = {'11': ['000000', '000005'], '12': ['000000']}
SEQS = ['11', '12']
REPO = os.path.dirname(os.path.dirname(os.path.dirname(__file__)))


def label_bytes(seed=0, values=RAW_IDS, n=NBYTES // 2):
    """Mostly empty (raw 0) like a real scene, ``values`` in one slab."""
    rng = np.random.default_rng(seed)
    out = np.zeros(n, '<u2')
    out[:n // 16] = rng.choice(np.asarray(values, '<u2'), n // 16)
    return out.tobytes()


def put(path, data):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, 'wb') as f:
        f.write(data)


@pytest.fixture
def data_root(tmp_path):
    """A dataset tree with voxels/*.bin of frames 11/0, 11/5 and 12/0 (and
    SSC labels beside them, which are not frames of their own)."""
    root = tmp_path / 'kitti'
    for seq, frames in FRAMES.items():
        for frame in frames:
            put(
                str(root / 'sequences' / seq / 'voxels' / f'{frame}.bin'),
                bytes(NBYTES // 16))
            put(
                str(root / 'sequences' / seq / 'voxels' / f'{frame}.label'),
                bytes(NBYTES))
    return str(root)


@pytest.fixture
def sub(tmp_path):
    """A complete submission folder for :func:`data_root`."""
    out = tmp_path / 'sub'
    for i, (seq, frames) in enumerate(FRAMES.items()):
        for j, frame in enumerate(frames):
            put(
                str(out / 'sequences' / seq / 'predictions' /
                    f'{frame}.label'), label_bytes(10 * i + j))
    return out


def pred(sub, seq, frame):
    return str(sub / 'sequences' / seq / 'predictions' / f'{frame}.label')


def check(path, data_root=None, **kw):
    kw.setdefault('sequences', SEQS)
    return check_submission(str(path), data_root=data_root, **kw)


def test_complete_folder_is_ok(sub, data_root):
    report = check(sub, data_root)
    assert report.ok, report.summary()
    assert (report.expected, report.found, report.valid) == (3, 3, 3)
    assert report.completeness_checked and report.kind == 'folder'
    assert report.missing == report.bad == report.extra == []
    assert report.size_bytes == 3 * NBYTES
    text = report.summary()
    assert text.splitlines()[0].endswith(': OK')
    assert 'completeness not checked' not in text
    assert '12,582,912 bytes (12.0 MiB' in text


def test_missing_frame(sub, data_root):
    os.remove(pred(sub, '12', '000000'))
    report = check(sub, data_root)
    assert not report.ok
    assert report.missing == ['sequences/12/predictions/000000.label']
    assert (report.expected, report.found) == (3, 2)
    assert '1 missing' in report.summary().splitlines()[0]


def test_many_missing_are_listed_first_n(sub, data_root):
    for i in range(1, 13):  # 12 more frames in the tree, none predicted
        put(
            os.path.join(data_root, 'sequences', '11', 'voxels',
                         f'{100 + i:06d}.bin'), bytes(NBYTES // 16))
    report = check(sub, data_root)
    assert len(report.missing) == 12
    assert 'missing (first 3 of 12)' in report.summary(max_items=3)


def test_wrong_size(sub, data_root):
    put(pred(sub, '11', '000005'), label_bytes()[:-2])
    # a uint8 file of train ids has half the bytes
    put(pred(sub, '11', '000000'), bytes(NBYTES // 2))
    report = check(sub, data_root)
    assert not report.ok and report.valid == 1
    assert [b[0] for b in report.bad] == [
        'sequences/11/predictions/000000.label',
        'sequences/11/predictions/000005.label'
    ]
    assert '2,097,152 bytes, expected 4,194,304' in report.bad[0][1]
    assert '4,194,302 bytes' in report.bad[1][1]


@pytest.mark.parametrize('value', [1, 9, 252, 300, 65535])
def test_values_outside_the_raw_ids(sub, data_root, value):
    # raw 1 (outlier) and 252 (moving-car) are raw labels, but not ones
    # learning_map_inv gives back; 300 and 65535 are no labels at all
    data = bytearray(label_bytes())
    data[100:102] = np.uint16(value).astype('<u2').tobytes()
    put(pred(sub, '12', '000000'), bytes(data))
    report = check(sub, data_root)
    assert not report.ok
    assert len(report.bad) == 1
    entry, why = report.bad[0]
    assert entry == 'sequences/12/predictions/000000.label'
    assert why.startswith('1 values are not raw ids') and str(value) in why
    # the same file passes when values are not read
    assert check(sub, data_root, check_values=False).ok


def test_train_ids_get_a_hint(sub, data_root):
    put(pred(sub, '11', '000000'), label_bytes(values=range(20)))
    report = check(sub, data_root)
    assert 'look like train ids' in report.bad[0][1]


def test_extra_files(sub, data_root):
    put(pred(sub, '11', '000001'), label_bytes())  # no voxels/000001.bin
    put(pred(sub, '08', '000000'), label_bytes())  # not a checked sequence
    put(str(sub / 'sequences' / '11' / 'predictions' / 'notes.txt'), b'x')
    put(str(sub / 'sequences' / 'description.txt'), b'x')  # wrong place
    report = check(sub, data_root)
    assert not report.ok and report.valid == 3
    assert report.extra == [
        'sequences/08/predictions/000000.label', 'sequences/11/predictions/'
        '000001.label', 'sequences/11/predictions/notes.txt',
        'sequences/description.txt'
    ]
    assert '4 extra' in report.summary()


def test_description_at_the_root_is_allowed(sub, data_root):
    put(str(sub / 'description.txt'), b'method name: test\n')
    report = check(sub, data_root)
    assert report.ok and report.has_description
    assert 'no description.txt' not in report.summary()
    os.remove(str(sub / 'description.txt'))
    report = check(sub, data_root)
    assert report.ok and not report.has_description  # optional
    assert 'no description.txt' in report.summary()


def test_hidden_temp_files_are_ignored(sub, data_root):
    tmp = str(sub / 'sequences' / '11' / 'predictions' /
              '.000000.label.1a2b3c4d.tmp')
    put(tmp, b'partial')
    report = check(sub, data_root)
    assert report.ok and 'hidden file' in report.summary()
    path, _ = write_submission_zip(str(sub), str(sub) + '.zip')
    assert not any('.tmp' in n for n in zipfile.ZipFile(path).namelist())


def test_without_data_root_only_the_format(sub):
    report = check(sub)
    assert report.ok and not report.completeness_checked
    assert report.expected == 0 and report.found == 3
    assert 'completeness not checked' in report.summary()
    # a split's sequence without any file is still an error
    report = check(sub, sequences=['11', '12', '13'])
    assert not report.ok
    assert report.errors == ['no prediction files for sequence(s) 13']
    # no split, no sequences: the sequences present
    report = check_submission(str(sub), split=None)
    assert report.ok and report.sequences == SEQS


def test_test_split_means_sequences_11_to_21(sub, data_root):
    report = check_submission(str(sub), data_root=data_root)
    assert report.sequences == [str(s) for s in range(11, 22)]
    # 13..21 have no voxels in this tree: their frames cannot be listed
    assert len(report.errors) == 9 and not report.ok
    assert 'sequences/13: no voxels/*.bin' in report.errors[0]
    assert report.split == 'test'


def test_folder_one_level_too_deep(sub, tmp_path):
    outer = tmp_path / 'outer'
    os.makedirs(outer)
    os.rename(sub, outer / 'inner')
    report = check(outer)
    assert not report.ok
    assert 'one level down, in inner/' in report.errors[0]


def test_zip_written_and_checked(sub, data_root, tmp_path):
    path, size = write_submission_zip(str(sub), description='method name: x')
    assert path == str(sub) + '.zip' and size == os.path.getsize(path)
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
        infos = {i.filename: i for i in zf.infolist()}
        assert zf.read('description.txt') == b'method name: x'
        for seq, frames in FRAMES.items():
            for frame in frames:
                entry = f'sequences/{seq}/predictions/{frame}.label'
                with open(pred(sub, seq, frame), 'rb') as f:
                    assert zf.read(entry) == f.read()
                assert infos[entry].compress_type == zipfile.ZIP_DEFLATED
    # the server looks for these directory entries
    for d in ('sequences/', 'sequences/11/', 'sequences/11/predictions/',
              'sequences/12/', 'sequences/12/predictions/'):
        assert d in names
    assert sorted(n for n in names if not n.endswith('/')) == [
        'description.txt', 'sequences/11/predictions/000000.label',
        'sequences/11/predictions/000005.label',
        'sequences/12/predictions/000000.label'
    ]
    assert [n for n in os.listdir(tmp_path) if n.endswith('.tmp')] == []
    report = check(path, data_root)
    assert report.ok, report.summary()
    assert report.kind == 'zip' and report.has_description
    assert report.size_bytes == size
    assert f'{size:,} bytes' in report.summary()
    # the labels compress: a zip far below 3 * 4 MiB
    assert size < 3 * NBYTES


def _rezip(src, dst, rename=lambda n: n, keep=lambda n: True):
    with zipfile.ZipFile(src) as zi, zipfile.ZipFile(dst, 'w') as zo:
        for info in zi.infolist():
            if keep(info.filename):
                zo.writestr(rename(info.filename), zi.read(info.filename))
    return dst


def test_zip_with_an_extra_directory_level(sub, data_root, tmp_path):
    good, _ = write_submission_zip(str(sub))
    bad = _rezip(good, str(tmp_path / 'deep.zip'), rename=lambda n: 'sub/' + n)
    report = check(bad, data_root)
    assert not report.ok
    assert len(report.errors) == 1
    assert "extra directory level 'sub/'" in report.errors[0]
    # the frames are still read under it
    assert report.found == report.valid == 3


def test_zip_without_directory_entries(sub, data_root, tmp_path):
    good, _ = write_submission_zip(str(sub))
    bad = _rezip(
        good, str(tmp_path / 'flat.zip'), keep=lambda n: not n.endswith('/'))
    report = check(bad, data_root)
    assert not report.ok and report.valid == 3
    assert report.errors[0].startswith('no directory entries sequences/, '
                                       'sequences/11/')


def test_zip_extra_missing_duplicate_and_name(sub, data_root, tmp_path):
    good, _ = write_submission_zip(str(sub))
    bad = _rezip(
        good,
        str(tmp_path / 'bad.zip'),
        keep=lambda n: not n.startswith('sequences/12/predictions/0'))
    with zipfile.ZipFile(bad, 'a') as zf:
        zf.writestr('README.md', b'x')
        with pytest.warns(UserWarning, match='Duplicate name'):
            zf.writestr('sequences/11/predictions/000005.label', b'')
    report = check(bad, data_root)
    assert report.missing == ['sequences/12/predictions/000000.label']
    assert report.extra == ['README.md']
    assert report.bad == [('sequences/11/predictions/000005.label',
                           'duplicate entry in the zip')]
    renamed = str(tmp_path / 'submission.zip.part')
    os.rename(good, renamed)
    report = check(renamed, data_root)
    assert not report.ok and '".zip"' in report.errors[0]


def test_not_a_submission(tmp_path):
    with pytest.raises(SubmissionError, match='no such folder'):
        check_submission(str(tmp_path / 'nope'))
    put(str(tmp_path / 'x.zip'), b'not a zip')
    with pytest.raises(SubmissionError, match='not a zip'):
        check_submission(str(tmp_path / 'x.zip'))
    with pytest.raises(SubmissionError, match='completion'):
        check_submission(str(tmp_path), task='segmentation')
    with pytest.raises(SubmissionError, match='unknown split'):
        check_submission(str(tmp_path), split='nope')
    with pytest.raises(SubmissionError, match='no sequences/'):
        write_submission_zip(str(tmp_path), str(tmp_path / 'a.zip'))


def test_zip_replaced_only_on_success(sub, tmp_path, monkeypatch):
    target = str(tmp_path / 'out.zip')
    put(target, b'previous')
    with pytest.raises(SubmissionError, match='end with ".zip"'):
        write_submission_zip(str(sub), str(tmp_path / 'out.tar'))

    calls = []

    def failing_write(self, filename, arcname=None, *a, **kw):
        calls.append(arcname)
        if len(calls) == 2:
            raise OSError('disk full')
        return real_write(self, filename, arcname, *a, **kw)

    real_write = zipfile.ZipFile.write
    monkeypatch.setattr(zipfile.ZipFile, 'write', failing_write)
    with pytest.raises(OSError, match='disk full'):
        write_submission_zip(str(sub), target)
    with open(target, 'rb') as f:
        assert f.read() == b'previous'
    assert sorted(os.listdir(tmp_path)) == ['out.zip', 'sub']
    monkeypatch.undo()
    path, size = write_submission_zip(str(sub), target)
    assert zipfile.is_zipfile(path) and size > len(b'previous')
    assert sorted(os.listdir(tmp_path)) == ['out.zip', 'sub']


# --------------------------------------------------------------------------- #
# the check command
def test_check_command_exit_codes(sub, data_root, capsys):
    assert check_cli.console_main(
        [str(sub), '--data-root', data_root, '--sequences', '11', '12']) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0] == f'submission {sub} (folder, completion): OK'
    os.remove(pred(sub, '11', '000005'))
    assert check_cli.console_main(
        [str(sub), '--data-root', data_root, '--sequences', '11', '12']) == 1
    out = capsys.readouterr().out
    assert 'NOT ACCEPTED (1 missing)' in out.splitlines()[0]
    assert 'missing: sequences/11/predictions/000005.label' in out
    # without --data-root: format only, passes
    assert check_cli.console_main([str(sub), '--sequences', '11', '12']) == 0
    assert 'completeness not checked' in capsys.readouterr().out


def test_check_command_errors_in_one_line(tmp_path, capsys):
    assert check_cli.console_main([str(tmp_path / 'nope.zip')]) == 1
    captured = capsys.readouterr()
    assert captured.out == ''
    assert captured.err.strip().splitlines() == [
        f'error: {tmp_path / "nope.zip"}: no such folder or zip file'
    ]
    assert check_cli.console_main([str(tmp_path), '--sequences', 'x1']) == 1
    assert 'sequence' in capsys.readouterr().err
    with pytest.raises(SystemExit):
        check_cli.parse_args([str(tmp_path), '--split', 'nope'])


def test_check_script(sub, data_root):
    script = os.path.join(REPO, 'tools', 'check_submission.py')
    proc = run_script(
        [sys.executable, script,
         str(sub), '--data-root', data_root],
        capture_output=True,
        text=True)
    assert proc.returncode == 1  # 13-21 are not in the tree
    assert 'NOT ACCEPTED' in proc.stdout
    assert 'found 3' not in proc.stdout and '3 valid' in proc.stdout

"""fileio.locks: exclusive_lock lets one holder in at a time."""
import os.path as osp
import threading

from sscp_plugin.fileio.locks import exclusive_lock


def test_exclusive_lock_one_holder_at_a_time(tmp_path):
    path = str(tmp_path / 'sub' / 'demo.lock')
    entered, leave = threading.Event(), threading.Event()

    def second():
        with exclusive_lock(path):
            entered.set()
            leave.wait(10)

    with exclusive_lock(path):
        assert osp.isfile(path)  # created with its parent directory
        other = threading.Thread(target=second, daemon=True)
        other.start()
        assert not entered.wait(0.3)  # blocked while the first holds it
    assert entered.wait(10)  # in once the first left
    leave.set()
    other.join(10)
    assert not other.is_alive()
    with exclusive_lock(path):  # released again; the file stays
        assert osp.isfile(path)


def test_exclusive_lock_released_on_error(tmp_path):
    path = str(tmp_path / 'x.lock')
    try:
        with exclusive_lock(path):
            raise KeyError('body')
    except KeyError:
        pass
    got = threading.Event()

    def take():
        with exclusive_lock(path):
            got.set()

    threading.Thread(target=take, daemon=True).start()
    assert got.wait(10)

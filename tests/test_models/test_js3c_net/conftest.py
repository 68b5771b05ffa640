"""The JS3C-Net tests run with one intra-op thread."""
import pytest
import torch


@pytest.fixture(autouse=True, scope='module')
def _one_thread():
    # the machine is shared: one intra-op thread is much faster under load
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)

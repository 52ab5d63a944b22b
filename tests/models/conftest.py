"""Model tests run single-threaded: the machine is shared, and oversubscribed intra-op threads
spin-wait on each other (a 2-thread forward pass under load can be 50x slower than 1 thread)."""

from __future__ import annotations

import pytest
import torch


@pytest.fixture(autouse=True)
def _one_intra_op_thread():
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)

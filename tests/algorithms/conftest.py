"""Algorithm tests use tiny networks: one intra-op thread is faster than two on a shared CPU
(thread spin-waits under contention), and it is restored after each test."""

import pytest
import torch


@pytest.fixture(autouse=True)
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)

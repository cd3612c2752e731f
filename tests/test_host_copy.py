"""orso_warp/host_copy.py: a device tensor's values read on the host after later work was enqueued."""

from __future__ import annotations

import pytest
import torch

from orso_warp.host_copy import HostCopy


def test_host_copy_holds_the_values_at_start_cpu():
    t = torch.arange(4.0)
    copy = HostCopy()
    copy.start(t)
    t.add_(10.0)  # later work on the tensor does not reach the copy
    assert copy.pending and copy.get().tolist() == [0.0, 1.0, 2.0, 3.0] and not copy.pending
    copy.start(t)
    copy.start(t * 2)  # a copy never read is replaced
    assert copy.get().tolist() == [20.0, 22.0, 24.0, 26.0]


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_host_copy_waits_for_the_work_before_it_and_not_after_cuda():
    x = torch.randn(4096, 4096, device="cuda")
    y = x @ x  # queued work the copy must wait for
    copy = HostCopy()
    copy.start(y[:2, :2].sum().view(1))
    expected = float((x[:2].double() @ x[:, :2].double()).sum())
    for _ in range(20):  # later work, enqueued before the read: the copy holds the earlier value
        y.mul_(0.0)
    got = float(copy.get()[0])
    assert copy.get().is_pinned()
    assert abs(got - expected) <= 1e-2 * (1 + abs(expected))

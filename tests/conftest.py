"""Shared fixtures: the real-data folder (tests skip when it is absent), small generated datasets and one
torch thread for the learned methods' tests."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

REALDATA = Path(__file__).resolve().parents[1].parent / "shared" / "realdata"


@pytest.fixture(scope="session")
def realdata() -> Path:
    """../shared/realdata, or skip the test when it is not there."""
    if not REALDATA.is_dir():
        pytest.skip(f"real samples not found at {REALDATA}")
    return REALDATA


@pytest.fixture(scope="session")
def one_torch_thread():
    """One torch thread (the learned methods' tests use it): the CI machine has 2 shared cores, where 2
    threads run slower, and one thread count keeps the determinism checks meaningful."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


"""Shared fixtures: the real-data folder (tests skip when it is absent), small generated datasets (a raw
7-Scenes folder and matr's reference data among them) and one torch thread for the learned methods' tests."""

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


@pytest.fixture(scope="session")
def matr_reference_data(tmp_path_factory) -> Path:
    """matr's reference data (`make_reference_data`): one synthetic room, 4 sequences of 24 frames at
    160x120 (seq-02 and seq-04 train, seq-01 and seq-03 test), 6-frame fragments, every 2nd frame an
    image: 24 + 24 samples. Made once for every test module that uses it."""
    from i2pbench.methods.matr.reference import make_reference_data

    return make_reference_data(tmp_path_factory.mktemp("matr_data"))


@pytest.fixture(scope="module")
def raw7(tmp_path_factory) -> Path:
    """A small native 7-Scenes folder: scene `room`, sequence 1 train and 2 test, 4 frames each."""
    import indoor_fixtures as fx

    root = tmp_path_factory.mktemp("raw7")
    fx.write_7scenes(root, "room", {1: "train", 2: "test"}, frames=4)
    return root


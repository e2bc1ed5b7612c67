"""A torch Dataset over an I2P data root."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from torch.utils.data import Dataset

from .reader import SampleReader
from .sample import Sample


class I2PDataset(Dataset):
    """Map-style Dataset of `Sample`s (or `transform(sample)`). Item k reads only its own sample (a
    format_version 2 row group holds one) and its cloud; it pickles without open files, so each
    DataLoader worker opens the parts it reads on first use (with `fork` too). `transform` must be
    picklable (module-level) for workers started by `spawn` or `forkserver`."""

    def __init__(self, reader: SampleReader, transform: Callable[[Sample], Any] | None = None):
        self.reader = reader
        self.transform = transform
        self._index = reader.index()

    def __len__(self) -> int:
        return len(self._index)

    def __getitem__(self, k: int) -> Any:
        sample = self.reader.read(*self._index[k])
        return sample if self.transform is None else self.transform(sample)

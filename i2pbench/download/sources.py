"""The download declarations of every registered dataset that has one (its converter's `download`)."""

from __future__ import annotations

from .spec import LicensedDataset, OpenDataset


def download_sources() -> dict[str, OpenDataset | LicensedDataset]:
    """Dataset name -> where its raw files come from, for the datasets that declare it."""
    from ..convert.base import CONVERTERS  # the converters are heavy: imported when asked, not with the CLI

    return {name: CONVERTERS.get(name).download for name in CONVERTERS.names() if CONVERTERS.get(name).download is not None}

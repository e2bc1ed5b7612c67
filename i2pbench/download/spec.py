"""The shapes of the download declarations (`sources.py`): what to fetch from where, and how each
archive unpacks into the raw layout `prepare` reads. Data only: the machinery is in the other modules."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Archive:
    """One archive of an open dataset.

    scene: the name `--scenes` picks it by (a 7-Scenes scene, a TUM sequence) or, where the archives are
        not per scene, what it holds (`imgs`, `pc`).
    url: the official address; its last path component is the file's name in the downloads folder.
    dest: the folder under the raw root that the archive's content becomes (`chess`, `rgbd-scenes-v2/imgs`).
    content: a glob matching an entry directly inside the archive's content folder (`TrainSplit.txt`):
        the shallowest folder of the unpacked archive holding such an entry is renamed to `dest`.
    nested: a glob of archives inside the content folder that are unpacked in place, each into a folder
        named after it (`seq-01.zip` -> `seq-01/`), and then deleted (7-Scenes' per-sequence zips).
    size, sha256: the exact byte count and SHA-256 where the host publishes them; None: recorded on the
        first download and checked on later ones.
    """

    scene: str
    url: str
    dest: str
    content: str
    nested: str | None = None
    size: int | None = None
    sha256: str | None = None

    @property
    def filename(self) -> str:
        return self.url.rsplit("/", 1)[-1]


@dataclass(frozen=True)
class OpenDataset:
    """A dataset whose archives anyone may fetch. `name` is the converter's name (`prepare NAME`);
    `whole` is set when the archives are not per scene and says why `--scenes` does not apply."""

    name: str
    title: str
    page: str
    licence: str
    archives: tuple[Archive, ...]
    whole: str | None = None


@dataclass(frozen=True)
class LicensedDataset:
    """A dataset behind a licence agreement: `download` prints `steps`, the `layout` (lines of the
    folder tree `prepare` reads) and the `prepare` command, and fetches nothing."""

    name: str
    title: str
    page: str
    licence: str
    steps: tuple[str, ...]
    layout: tuple[str, ...]
    prepare: str

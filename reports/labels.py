"""Column and block labels as the paper writes them: each dataset's own scene labels (its converter's
`scene_letters`, e.g. 7-Scenes' C, F, ..., or `scene_label`, e.g. RG-{n}, fr{n}), the protocol's own
`TRAIN->TEST` labels with a real arrow."""

from __future__ import annotations

from i2pbench.convert import CONVERTERS


def scene_labels(names: list[str]) -> dict[str, str]:
    """Short labels of `dataset/scene` names: 7-Scenes letters, RG-1 style prefixes for numbered scenes
    of known datasets, else unique initials, else the scene names themselves."""
    labels: dict[str, str] = {}
    by_dataset: dict[str, list[str]] = {}
    for name in dict.fromkeys(names):
        dataset, _, scene = name.rpartition("/")
        by_dataset.setdefault(dataset, []).append(scene)
    for dataset, scenes in by_dataset.items():
        labels.update({f"{dataset}/{s}" if dataset else s: label for s, label in _dataset_labels(dataset, scenes).items()})
    return labels


def _dataset_labels(dataset: str, scenes: list[str]) -> dict[str, str]:
    converter = CONVERTERS.get(dataset) if dataset in CONVERTERS.names() else None
    letters = converter.scene_letters if converter is not None else {}
    if letters and all(s in letters for s in scenes):
        return {s: letters[s] for s in scenes}
    pattern = converter.scene_label if converter is not None else ""
    digits = {s: "".join(ch for ch in s if ch.isdigit()) for s in scenes}
    if pattern and all(digits.values()) and len(set(digits.values())) == len(scenes):
        return {s: pattern.format(n=int(d)) for s, d in digits.items()}
    initials = {s: s[:1].upper() for s in scenes}
    if len(set(initials.values())) == len(scenes):
        return initials
    return {s: s for s in scenes}


def column_label(text: str) -> str:
    """A protocol label as shown: `C->F` with a real arrow."""
    return text.replace("->", "→")

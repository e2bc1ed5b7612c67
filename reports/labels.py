"""Column and block labels as the paper writes them: 7-Scenes letters (C, F, ...), RG-1 / SC-1 / fr1 style
prefixes for numbered scenes, the protocol's own `TRAIN->TEST` labels with a real arrow."""

from __future__ import annotations

# Short names of the 7-Scenes scenes as the paper writes them (C -> F = trained on Chess, tested on Fire).
SEVEN_SCENES_LETTERS = {"chess": "C", "fire": "F", "heads": "H", "office": "O", "pumpkin": "P", "redkitchen": "K", "kitchen": "K", "stairs": "S"}
# Dataset prefixes of the cross-dataset table (RG-1 = the first RGB-D Scenes v2 test scene).
DATASET_PREFIX = {"rgbdv2": "RG", "scannet": "SC", "selfcollected": "SE", "self-collected": "SE", "tum": "fr"}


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
    if all(s.lower() in SEVEN_SCENES_LETTERS for s in scenes):
        return {s: SEVEN_SCENES_LETTERS[s.lower()] for s in scenes}
    prefix = DATASET_PREFIX.get(dataset.lower())
    digits = {s: "".join(ch for ch in s if ch.isdigit()) for s in scenes}
    if prefix and all(digits.values()) and len(set(digits.values())) == len(scenes):
        return {s: f"{prefix}-{int(d)}" if prefix != "fr" else f"fr{int(d)}" for s, d in digits.items()}
    initials = {s: s[:1].upper() for s in scenes}
    if len(set(initials.values())) == len(scenes):
        return initials
    return {s: s for s in scenes}


def column_label(text: str) -> str:
    """A protocol label as shown: `C->F` with a real arrow."""
    return text.replace("->", "→")

"""Weights shipped with the suite (`methods/matr/weights/<name>/`) and weights given by path.

A weights folder holds what a training leaves (`checkpoint`): `model.safetensors`, `config.json` (the
resolved config and its training key) and `train_log.jsonl`, plus `RECIPE.md`: the command, the data and
its seed that made them. `MatrConfig.weights` names one: a shipped name (`synth-small`) or a path to
such a folder. Training then starts from those weights instead of a fresh initialisation (a method
built on MATR, such as `hgi2p`, takes MATR's part of them); `epochs = 0` uses them as they are. (A
`weights` naming a file is an official 2D3D-MATR checkpoint instead: `official`.)
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file

from i2pbench.errors import ConfigError

from .checkpoint import CONFIG_FILE, MODEL_FILE
from .config import KEY_NEUTRAL, MatrConfig, is_checkpoint_file

SHIPPED_DIR = Path(__file__).parent / "weights"

# The fields that decide what the network computes from its input (layer sizes, the input it is fed,
# the point pyramid): weights trained with other values would load into the wrong function, or not at all.
MODEL_FIELDS = (
    "fidelity", "image_width", "image_height", "coarse_grid", "patch_levels", "image_encoder", "image_base_channels", "input_color",
    "cloud_frame", "fine_dim", "max_points", "num_stages", "base_voxel", "kpconv_radius", "kpconv_sigma", "kernel_size",
    "point_init_dim", "neighbor_limit", "points_per_node", "norm_groups", "transformer_dim", "transformer_heads",
    "transformer_blocks", "fourier_frequencies",
)  # fmt: skip


def shipped_weights() -> list[str]:
    """Names of the weights shipped in the package."""
    return sorted(p.name for p in SHIPPED_DIR.iterdir() if (p / MODEL_FILE).is_file()) if SHIPPED_DIR.is_dir() else []


def weights_folder(name: str) -> Path:
    """The folder of shipped weights `name`, or `name` read as a path to a weights folder (ConfigError
    listing the shipped names when neither exists)."""
    shipped = SHIPPED_DIR / name
    if "/" not in name and (shipped / MODEL_FILE).is_file():
        return shipped
    folder = Path(name).expanduser()
    if (folder / MODEL_FILE).is_file() and (folder / CONFIG_FILE).is_file():
        return folder
    raise ConfigError(f"matr weights {name!r}: neither shipped weights ({', '.join(shipped_weights()) or 'none'}) nor a folder holding {MODEL_FILE} and {CONFIG_FILE}")


def weights_file(name: str) -> Path:
    """The file `MatrConfig.weights` loads: an official checkpoint file itself, else the weights folder's
    model.safetensors."""
    return Path(name).expanduser() if is_checkpoint_file(name) else weights_folder(name) / MODEL_FILE


def describe_weights(name: str) -> str:
    """One line on what `weights` are and how they were made (their recipe.json), for captions."""
    if is_checkpoint_file(name):
        return f"the official 2D3D-MATR checkpoint {Path(name).name}"
    try:
        folder = weights_folder(name)
        recipe = json.loads((folder / "recipe.json").read_text())
    except (ConfigError, OSError):
        return f"weights {name} (no recipe found)"
    corpus = recipe["corpus"]
    where = f"methods/matr/weights/{folder.name}" if folder.parent == SHIPPED_DIR else str(folder)
    start = recipe["overrides"].get("weights")
    started = f" on top of the {total_epochs(start)} of weights {start}" if start else ""
    return (
        f"weights {recipe['name']} ({recipe['method']} pre-trained on {recipe['samples']} samples of {corpus['scenes']} procedural rooms, "
        f"`i2pbench synth` seed {corpus['seed']}, {recipe['epochs']} epochs{started}; {where}/RECIPE.md)"
    )


def total_epochs(name: str) -> int:
    """Epochs of pre-training behind weights `name`: their recipe's, plus those of the weights it started from."""
    recipe = json.loads((weights_folder(name) / "recipe.json").read_text())
    start = recipe["overrides"].get("weights")
    return recipe["epochs"] + (total_epochs(start) if start else 0)


def recorded_config(folder: Path) -> dict[str, Any]:
    """The config mapping a weights folder was trained with."""
    return json.loads((folder / CONFIG_FILE).read_text())["config"]


def load_weights(name: str, config: MatrConfig) -> dict[str, torch.Tensor]:
    """The state dict of weights `name`, after checking that they were trained for the network `config`
    describes (ConfigError naming every differing field otherwise)."""
    folder = weights_folder(name)
    recorded = recorded_config(folder)
    differing = []
    for field in MODEL_FIELDS:
        value, there = getattr(config, field), recorded.get(field, KEY_NEUTRAL.get(field))  # fields added later: their neutral value
        if (list(value) if isinstance(value, tuple) else value) != there:
            differing.append(f"{field} = {there!r} there, {value!r} here")
    if differing:
        raise ConfigError(f"matr weights {name!r} ({folder}) were trained for another network: " + "; ".join(differing) + f" (set preset = {recorded.get('preset')!r})")
    return load_file(str(folder / MODEL_FILE))

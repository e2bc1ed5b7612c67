"""What a training leaves in its workdir, and reading it back. No pickled code anywhere:

- `config.json`: the resolved config, its training key and a format version;
- `checkpoints/epoch-NNN.pt`: after every epoch, the model, optimizer and scheduler state dicts
  (tensors and plain values only: read with `torch.load(weights_only=True)`), the last two kept;
- `model.safetensors`: the final weights (written when the last epoch is done);
- `train_log.jsonl`: one JSON line per epoch (losses, validation figure, seconds).
Every file is written to a temporary name and renamed, so an interruption never leaves half a file.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file

from i2pbench.config import to_mapping

from .config import MatrConfig, training_key

FORMAT = 1
CONFIG_FILE, MODEL_FILE, LOG_FILE, CHECKPOINT_DIR = "config.json", "model.safetensors", "train_log.jsonl", "checkpoints"
KEEP_CHECKPOINTS = 2


class WorkdirMismatch(ValueError):
    """The workdir holds a training of another configuration."""


def _replace_atomic(path: Path, write) -> None:
    tmp = path.with_name(path.name + ".tmp")
    write(tmp)
    os.replace(tmp, path)


def check_or_write_config(workdir: Path, config: MatrConfig) -> None:
    """Write config.json, or check that the one there has this training key."""
    path = workdir / CONFIG_FILE
    key = training_key(config)
    if path.is_file():
        stored = json.loads(path.read_text())
        if stored.get("training_key") != key:
            raise WorkdirMismatch(f"{workdir} holds a matr training of another configuration (training key {stored.get('training_key')} != {key}); use another workdir")
        return
    workdir.mkdir(parents=True, exist_ok=True)
    text = json.dumps({"format": FORMAT, "training_key": key, "config": to_mapping(config)}, indent=2, sort_keys=True)
    _replace_atomic(path, lambda p: p.write_text(text))


def save_checkpoint(workdir: Path, epoch: int, key: str, states: dict[str, Any]) -> Path:
    """Save the state dicts after `epoch` completed epochs; older checkpoints beyond the last two go."""
    folder = workdir / CHECKPOINT_DIR
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"epoch-{epoch:03d}.pt"
    _replace_atomic(path, lambda p: torch.save({"epoch": epoch, "training_key": key, **states}, p))
    for old in sorted(folder.glob("epoch-*.pt"))[:-KEEP_CHECKPOINTS]:
        old.unlink()
    return path


def latest_checkpoint(workdir: Path, key: str) -> dict[str, Any] | None:
    """The newest checkpoint's contents (tensors on the CPU), or None; a checkpoint of another
    training key raises WorkdirMismatch."""
    found = sorted((workdir / CHECKPOINT_DIR).glob("epoch-*.pt"))
    if not found:
        return None
    state = torch.load(found[-1], map_location="cpu", weights_only=True)
    if state.get("training_key") != key:
        raise WorkdirMismatch(f"{found[-1]} belongs to another training (key {state.get('training_key')} != {key})")
    return state


def save_model(workdir: Path, model: torch.nn.Module, key: str, epochs: int) -> None:
    """The final weights as safetensors, with the training key and epoch count as metadata."""
    state = {k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()}
    _replace_atomic(workdir / MODEL_FILE, lambda p: save_file(state, str(p), metadata={"training_key": key, "epochs": str(epochs), "format": str(FORMAT)}))


def load_model_state(workdir: Path, key: str, device: torch.device | str = "cpu") -> dict[str, torch.Tensor]:
    """The final weights of the training in `workdir`, onto `device`; FileNotFoundError before the
    training finished, WorkdirMismatch for another configuration."""
    path = workdir / MODEL_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no trained matr model (has fit finished on this workdir?)")
    with safe_open(str(path), "pt") as f:
        stored = (f.metadata() or {}).get("training_key")
    if stored != key:
        raise WorkdirMismatch(f"{path} was trained with another configuration (training key {stored} != {key})")
    return load_file(str(path), device=str(device))


def append_log(workdir: Path, record: dict[str, Any]) -> None:
    """Append one epoch's record to train_log.jsonl."""
    with open(workdir / LOG_FILE, "a") as f:
        f.write(json.dumps(record, sort_keys=True) + "\n")


def read_log(workdir: Path) -> list[dict[str, Any]]:
    """Every record of train_log.jsonl, in order."""
    path = workdir / LOG_FILE
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.is_file() else []


def truncate_log(workdir: Path, epochs: int) -> None:
    """Drop log records beyond `epochs` completed epochs (written by a run interrupted before its
    checkpoint), so a resumed training logs every epoch once."""
    records = read_log(workdir)
    kept = [r for r in records if r.get("epoch", 0) <= epochs]
    if len(kept) != len(records):
        text = "".join(json.dumps(r, sort_keys=True) + "\n" for r in kept)
        _replace_atomic(workdir / LOG_FILE, lambda p: p.write_text(text))

"""The synthetic reference setup of `matr`: a small synthetic room dataset and a `tiny` model trained on
it. The tests build the same data; the model trained here for longer than a test can afford is
shipped under tests/data/matr_tiny (weights, config, training log) for the registration tests.

Regenerate (about 12 minutes on 2 shared CPU cores) after any change to the model or the data pipeline:
    .venv/bin/python -m i2pbench.methods.matr.reference tests/data/matr_tiny
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path

import torch

from i2pbench.config import from_mapping
from i2pbench.convert import CONVERTERS, PrepareConfig
from i2pbench.convert.pipeline import prepare
from i2pbench.method import FitConfig
from i2pbench.reader import SampleReader
from i2pbench.segment import annotator_factory
from i2pbench.synth import synthesize
from i2pbench.synth.config import SynthConfig

from .checkpoint import CONFIG_FILE, LOG_FILE, MODEL_FILE
from .config import MatrConfig
from .method import Matr

REFERENCE_EPOCHS = 120  # x 21 training samples: about 2500 steps
REFERENCE_FIT = FitConfig(protocol="reference", cell="matr", seed=0)


def make_reference_data(root: Path, segmenter: str | None = None) -> Path:
    """One synthetic 7-Scenes-layout room, four sequences of 24 frames prepared at 160x120 (seq-02 and
    seq-04 are the train split, seq-01 and seq-03 the test split), 6-frame fragments, every 2nd frame an
    image: 24 + 24 samples; with `segmenter`, segments and GT edges too. Returns the data root."""
    root = Path(root)
    synthesize(root / "raw", "7scenes", scenes=1, frames=24, seed=0, config=SynthConfig(sequences_per_scene=4))
    config = PrepareConfig(fragment_frames=6, stride=2, width=160, height=120, voxel=0.03, max_points=6000, segmenter=segmenter)
    prepare(CONVERTERS.get("7scenes")(root / "raw"), root / "data", config, None, progress=False, annotator=annotator_factory(segmenter))
    return root / "data"


def train_reference_model(data: Path, out: Path, epochs: int = REFERENCE_EPOCHS) -> Path:
    """Train the tiny preset for `epochs` on the reference data's train split (one torch thread, so
    the result is reproducible) and keep its weights, config and log in `out`."""
    torch.set_num_threads(1)
    samples = list(SampleReader(data, splits=["train"]))
    with tempfile.TemporaryDirectory() as tmp:
        config = from_mapping(MatrConfig, {"epochs": epochs, "val_max_samples": 1, "num_workers": 1}, "reference")
        Matr(config).fit(samples, REFERENCE_FIT, Path(tmp))
        out.mkdir(parents=True, exist_ok=True)
        for name in (MODEL_FILE, CONFIG_FILE, LOG_FILE):
            shutil.copy(Path(tmp) / name, out / name)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description="Train matr's reference tiny model on synthetic rooms.")
    parser.add_argument("out", type=Path, help="folder for model.safetensors, config.json and train_log.jsonl")
    parser.add_argument("--epochs", type=int, default=REFERENCE_EPOCHS)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        train_reference_model(make_reference_data(Path(tmp)), args.out, args.epochs)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

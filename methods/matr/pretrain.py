"""The pre-training recipe of the shipped weights: a seeded corpus of procedural rooms, a method trained on
all of it with checkpoints and resume, and the weights folder it exports (`weights`).

    .venv/bin/python -m i2pbench.methods.matr.pretrain runs/pretrain --method matr --name synth-small

Stages, each resumable: `OUT/raw` (`i2pbench synth`, the rooms of `Corpus`; kept when its synth.json
matches), `OUT/data` (`prepare 7scenes`, resumed scene by scene), `OUT/work/<method>-<name>` (the
training: a rerun resumes from its newest checkpoint), `OUT/weights/<name>` (the exported folder, with
RECIPE.md saying how it was made). The rooms use seeds no demo or held-out set uses: the demo's rooms
are seed 0, `HELD_OUT_SEED` names the rooms the weights are checked on (docs/methods/matr.md).
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch

from i2pbench.config import to_mapping
from i2pbench.convert import CONVERTERS, PrepareConfig
from i2pbench.convert.pipeline import prepare
from i2pbench.method import FitConfig, create_method
from i2pbench.reader import SampleReader
from i2pbench.runplan import TrainSamples
from i2pbench.segment import annotator_factory
from i2pbench.synth import read_manifest, synthesize

from .checkpoint import CONFIG_FILE, LOG_FILE, MODEL_FILE, read_log
from .weights import total_epochs

HELD_OUT_SEED = 2000  # procedural rooms never used in pre-training (nor in the demo, whose rooms are seed 0)
PROTOCOL = "pretrain-synth"


@dataclass(frozen=True)
class Corpus:
    """The pre-training rooms: `i2pbench synth --layout 7scenes` with these settings, prepared as the demo
    prepares its data (MATR fragments of `fragment_frames`, every `stride`-th frame an image, slic segments)."""

    seed: int = 1000
    scenes: int = 20
    frames: int = 30
    fragment_frames: int = 12
    stride: int = 2
    segmenter: str = "slic"


def make_corpus(out: Path, corpus: Corpus) -> Path:
    """Synthesize (unless OUT/raw already holds these rooms) and prepare the corpus; returns the data root."""
    raw, data = out / "raw", out / "data"
    made = raw / "synth.json"
    if not (made.is_file() and (m := read_manifest(raw))["seed"] == corpus.seed and m["frames"] == corpus.frames and len(m["scenes"]) == corpus.scenes):
        synthesize(raw, "7scenes", corpus.scenes, corpus.frames, corpus.seed, overwrite=True)
    config = PrepareConfig(fragment_frames=corpus.fragment_frames, stride=corpus.stride, segmenter=corpus.segmenter)
    prepare(CONVERTERS.get("7scenes")(raw), data, config, progress=False, annotator=annotator_factory(corpus.segmenter))
    return data


def corpus_samples(data: Path) -> TrainSamples:
    """Every sample of the corpus (both splits: none of it is a test set)."""
    by_scene: dict[tuple[str, str], list[str]] = {}
    for _, _, sample_id in SampleReader(data).index():  # ids are dataset/scene/sequence/frame
        dataset, scene = sample_id.split("/")[:2]
        by_scene.setdefault((dataset, scene), []).append(sample_id)
    return TrainSamples(data, [(dataset, scene, ids) for (dataset, scene), ids in sorted(by_scene.items())])


def export(workdir: Path, target: Path, recipe: dict[str, Any]) -> Path:
    """Copy the trained model, its config and log from `workdir` into `target` with RECIPE.md / recipe.json."""
    target.mkdir(parents=True, exist_ok=True)
    for name in (MODEL_FILE, CONFIG_FILE, LOG_FILE):
        shutil.copy(workdir / name, target / name)
    (target / "recipe.json").write_text(json.dumps(recipe, indent=2, sort_keys=True) + "\n")
    c = recipe["corpus"]
    lines = [
        f"# {recipe['name']}: `{recipe['method']}` pre-trained on procedural rooms",
        "",
        f"Made by `{recipe['command']}` ({recipe['protocol']}).",
        f"- Corpus: `i2pbench synth --layout 7scenes --scenes {c['scenes']} --frames {c['frames']} --seed {c['seed']}`, prepared by",
        f"  `prepare 7scenes --fragment-frames {c['fragment_frames']} --stride {c['stride']} --segmenter {c['segmenter']}`: {recipe['samples']} samples, both splits.",
        f"- Config: `{json.dumps(recipe['overrides'], sort_keys=True)}` on the method's defaults (the resolved config is config.json).",
        *([f"- Started from the weights `{start}` (their RECIPE.md); {total_epochs(start) + recipe['epochs']} epochs of pre-training in all."] if (start := recipe["overrides"].get("weights")) else []),
        f"- Training: {recipe['epochs']} epochs, {recipe['wall_seconds'] / 60:.0f} min wall on {recipe['machine']}, torch {recipe['torch']}, {recipe['threads']} torch thread(s);",
        "  the per-epoch losses and held-out figures are train_log.jsonl.",
        f"- Never seen in training: the demo's rooms (seed 0) and the held-out rooms (seed {HELD_OUT_SEED}).",
    ]
    (target / "RECIPE.md").write_text("\n".join(lines) + "\n")
    return target


def training_seconds(workdir: Path) -> float:
    """Wall seconds of the training's epochs, from its log (so a resumed training counts every epoch once)."""
    return sum(record["seconds"] for record in read_log(workdir))


def pretrain(out: Path, method: str, name: str, overrides: dict[str, Any], corpus: Corpus = Corpus(), threads: int = 2, data: Path | None = None, device: str = "cpu") -> Path:
    """Run (or resume) the recipe for `method` with config `overrides`; returns the exported weights
    folder. `data`: the corpus already prepared elsewhere (the same rooms and settings), used as it is."""
    torch.set_num_threads(threads)
    out = Path(out)
    data = Path(data) if data is not None else make_corpus(out, corpus)
    samples = corpus_samples(data)
    instance = create_method(method, overrides)
    workdir = out / "work" / f"{method}-{name}"
    instance.fit(samples, FitConfig(protocol=PROTOCOL, cell="synth", seed=0, device=device), workdir)
    recipe = {
        "name": name, "method": method, "protocol": PROTOCOL, "overrides": overrides, "corpus": asdict(corpus),
        "samples": len(samples), "epochs": instance.config.epochs, "config": to_mapping(instance.config),
        "wall_seconds": training_seconds(workdir), "threads": threads, "torch": torch.__version__,
        "machine": f"{platform.machine()} CPU" if device == "cpu" else f"{platform.machine()}, {torch.cuda.get_device_name(device)}",
        "command": f"python -m i2pbench.methods.matr.pretrain OUT --method {method} --name {name}" + "".join(f" --set {k}={json.dumps(v)}" for k, v in overrides.items()),
    }  # fmt: skip
    return export(workdir, out / "weights" / name, recipe)


def _assignment(text: str) -> tuple[str, Any]:
    key, _, value = text.partition("=")
    return key, json.loads(value)


def main() -> None:
    parser = argparse.ArgumentParser(description="Pre-train a learned method on procedural rooms and export its weights.")
    parser.add_argument("out", type=Path, help="folder for the corpus, the training and the exported weights")
    parser.add_argument("--method", default="matr")
    parser.add_argument("--name", default="synth-small", help="name of the exported weights folder")
    parser.add_argument("--set", dest="overrides", action="append", type=_assignment, default=[], help='a config field as KEY=JSON, e.g. --set preset="small"')
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--device", default="cpu", help="torch device of the training (cpu, cuda, cuda:1)")
    parser.add_argument("--data", type=Path, default=None, help="the corpus, already prepared with the recipe's settings (skips synth and prepare)")
    args = parser.parse_args()
    overrides = {"preset": "small", **dict(args.overrides)}
    print(f"wrote {pretrain(args.out, args.method, args.name, overrides, threads=args.threads, data=args.data, device=args.device)}")


if __name__ == "__main__":
    main()

"""Weights shipped with `matr` and weights given by path: found by name, checked against the network they are
loaded into, used as they are (`epochs = 0`) or as a training's start, and (for a method built on MATR)
loaded into MATR's part only."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch

from i2pbench.config import from_mapping
from i2pbench.errors import ConfigError
from i2pbench.method import FitConfig
from i2pbench.methods.matr import Matr, MatrConfig
from i2pbench.methods.matr.checkpoint import WorkdirMismatch
from i2pbench.methods.matr.config import training_key
from i2pbench.methods.matr.model import MatrModel
from i2pbench.methods.matr.pretrain import HELD_OUT_SEED
from i2pbench.methods.matr.train import load_start_state
from i2pbench.methods.identity_prior import IdentityPrior
from i2pbench.methods.matr.weights import load_weights, shipped_weights, weights_folder

REFERENCE = Path(__file__).parent / "data" / "matr_tiny"  # a weights folder too (no RECIPE: a test fixture)
FIT = FitConfig(protocol="test", cell="weights", seed=0)
RR_HELD_OUT = 0.2  # measured 0.25 on this room's 24 samples (room01 is the hardest of the 4 held-out rooms for matr)


def mean(rows: list[dict], key: str) -> float:
    return sum(r[key] for r in rows) / len(rows)


def recorded(folder: Path) -> dict:
    return json.loads((folder / "config.json").read_text())


@pytest.mark.parametrize("name", shipped_weights())
def test_shipped_weights_match_their_recorded_training(name):
    from i2pbench.method import METHODS

    folder = weights_folder(name)
    stored = recorded(folder)
    recipe = json.loads((folder / "recipe.json").read_text())
    method = METHODS.get(recipe["method"])  # matr, or a method built on it (its own config and network)
    config = from_mapping(method.Config, stored["config"], name)
    assert training_key(config) == stored["training_key"]
    model = method.recipe.model(config)
    model.load_state_dict(load_weights(name, config))  # strict: every tensor of the network, nothing else
    assert recipe["name"] == name and recipe["epochs"] == config.epochs
    assert recipe["corpus"]["seed"] not in (0, HELD_OUT_SEED)  # neither the demo's rooms nor the held-out ones
    assert f"--seed {recipe['corpus']['seed']}" in (folder / "RECIPE.md").read_text()


def test_there_are_shipped_weights():
    assert "synth-small" in shipped_weights()


def test_unknown_weights_name_lists_the_shipped_ones():
    with pytest.raises(ConfigError, match="synth-small"):
        weights_folder("no-such-weights")


def test_weights_for_another_network_are_refused_naming_the_fields():
    config = from_mapping(MatrConfig, {**recorded(REFERENCE)["config"], "fine_dim": 16}, "test")
    with pytest.raises(ConfigError, match=r"fine_dim = 32 there, 16 here"):
        load_weights(str(REFERENCE), config)


def test_weights_are_part_of_the_training_key_only_when_set():
    assert training_key(MatrConfig()) == training_key(MatrConfig(weights=""))
    assert training_key(MatrConfig()) != training_key(MatrConfig(weights="synth-small"))


def test_epochs_zero_needs_weights():
    with pytest.raises(ValueError, match="epochs must be at least 1"):
        MatrConfig(epochs=0)


def test_epochs_zero_uses_the_weights_as_they_are(tmp_path, matr_reference_data, one_torch_thread):
    from i2pbench.reader import SampleReader

    samples = list(SampleReader(matr_reference_data, splits=["train"]))[:4]
    config = from_mapping(MatrConfig, {**recorded(REFERENCE)["config"], "weights": str(REFERENCE), "epochs": 0}, "test")
    method = Matr(config)
    method.fit(samples, FIT, tmp_path / "w")
    expected = load_weights(str(REFERENCE), config)
    assert all(torch.equal(value, expected[key]) for key, value in method.model.state_dict().items())


def test_a_derived_model_takes_matr_part_and_keeps_its_own_initialisation():
    class Derived(MatrModel):
        def __init__(self, config):
            super().__init__(config)
            self.extra = torch.nn.Linear(3, 3)

    config = MatrConfig()
    base = MatrModel(config).state_dict()
    model = Derived(config)
    before = model.extra.weight.detach().clone()
    load_start_state(model, base)
    assert torch.equal(model.backbone2d.encoder.stem[0].weight, base["backbone2d.encoder.stem.0.weight"])
    assert torch.equal(model.extra.weight, before)
    with pytest.raises(WorkdirMismatch, match="unexpected"):
        load_start_state(MatrModel(config), {**base, "stray.weight": torch.zeros(1)})
    with pytest.raises(WorkdirMismatch, match="missing"):
        load_start_state(model, {k: v for k, v in base.items() if not k.startswith("transformer.")})


@pytest.mark.e2e
def test_shipped_weights_register_rooms_never_seen_in_pre_training(tmp_path, one_torch_thread):
    """The demo's matr weights as shipped (no fine-tuning) on a procedural room of the held-out seed, at the
    demo's prior (5 deg / 10 cm) and PnP setting: far more pairs register at RMSE < 5 cm than the prior
    itself, and its matches beat the untrained network's IR."""
    from i2pbench.convert import CONVERTERS, PrepareConfig
    from i2pbench.convert.pipeline import prepare
    from i2pbench.evaluate import EvalConfig, score_sample
    from i2pbench.jobs import prior_for
    from i2pbench.protocol import PriorNoise, load_protocol
    from i2pbench.reader import SampleReader
    from i2pbench.synth import synthesize

    synthesize(tmp_path / "raw", "7scenes", scenes=1, frames=24, seed=HELD_OUT_SEED)
    prepare(CONVERTERS.get("7scenes")(tmp_path / "raw"), tmp_path / "data", PrepareConfig(fragment_frames=12, stride=2), progress=False)
    samples = list(SampleReader(tmp_path / "data"))
    demo = load_protocol("demo")
    name = demo.methods["matr"]["weights"]
    stored = recorded(weights_folder(name))["config"]
    shipped = Matr(from_mapping(MatrConfig, {**stored, "weights": name, "epochs": 0}, "test"))
    shipped.fit(samples[:2], FIT, tmp_path / "w")
    untrained = Matr(from_mapping(MatrConfig, stored, "test"))
    untrained.model = MatrModel(untrained.config).eval()
    evaluation = demo.evaluation
    priors = [prior_for(s, PriorNoise(5.0, 0.1), 0) for s in samples]

    def scored(method) -> list[dict]:
        return [score_sample(s, method.predict(s, prior), evaluation) for s, prior in zip(samples, priors)]

    trained, fresh, floor = scored(shipped), scored(untrained), scored(IdentityPrior())
    assert mean(floor, "RR") == 0.0
    assert mean(trained, "RR") >= RR_HELD_OUT
    assert mean(trained, "IR") > 3 * mean(fresh, "IR")


def test_start_weights_are_granted_to_the_sandbox_and_fingerprinted():
    from i2pbench.manifest import sha256_file

    config = from_mapping(MatrConfig, {**recorded(REFERENCE)["config"], "weights": str(REFERENCE), "epochs": 0}, "test")
    method = Matr(config)
    assert method.sandbox_reads() == (REFERENCE,)
    assert method.fingerprint()["weights_sha256"] == sha256_file(REFERENCE / "model.safetensors")
    assert Matr(MatrConfig()).sandbox_reads() == () and "weights_sha256" not in Matr(MatrConfig()).fingerprint()


def test_the_caption_names_the_start_weights_and_how_they_were_used():
    from types import SimpleNamespace

    from i2pbench.reports.captions import models_text

    config = {"resolved": {"methods": {"matr": {"config": {"preset": "small", "fidelity": "project", "weights": "synth-small", "epochs": 0}},
                          "hgi2p": {"config": {"preset": "small", "fidelity": "project", "weights": "synth-small", "epochs": 3}}}}}  # fmt: skip
    text = models_text(SimpleNamespace(config=config, methods=["matr", "hgi2p"]))
    recipe = json.loads((weights_folder("synth-small") / "recipe.json").read_text())
    assert f"matr from weights synth-small (matr pre-trained on {recipe['samples']} samples of 20 procedural rooms" in text
    assert "seed 1000, 6 epochs" in text and "used as they are" in text
    assert "hgi2p from weights synth-small" in text and "fine-tuned 3 epochs on the cell's train split" in text


def test_weights_that_continue_others_count_both_trainings(tmp_path):
    """A recipe that started from other weights (`--set weights=...`): its caption line and total epochs
    include the start's pre-training."""
    from i2pbench.methods.matr.weights import describe_weights, total_epochs

    start = json.loads((weights_folder("synth-small") / "recipe.json").read_text())
    folder = tmp_path / "continued"
    shutil.copytree(weights_folder("synth-small"), folder)
    recipe = {**start, "name": "continued", "epochs": 4, "overrides": {**start["overrides"], "weights": "synth-small"}}
    (folder / "recipe.json").write_text(json.dumps(recipe))
    assert total_epochs(str(folder)) == 4 + start["epochs"]
    assert f"4 epochs on top of the {start['epochs']} of weights synth-small" in describe_weights(str(folder))

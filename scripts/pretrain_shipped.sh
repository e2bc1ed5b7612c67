#!/usr/bin/env bash
# Remake the shipped weights (methods/matr/weights/): the three stages of the pretrain-synth recipe, each
# resumable (a rerun picks up at its last checkpoint; the corpus is made once under OUT). Extra arguments
# go to every stage after its own settings, e.g. `--device cuda` or `--threads 2`.
#   bash scripts/pretrain_shipped.sh OUT [--device cuda]
# On 2 CPU cores: about 12 + 35 + 26 minutes of training (docs/methods/matr.md, docs/methods/hgi2p.md).
# The later stages start from the earlier ones by name: copy OUT/weights/<name> into
# methods/matr/weights/ before the next stage (done below) so that `weights = "<name>"` finds them.
set -euo pipefail
out=${1:?usage: bash scripts/pretrain_shipped.sh OUT [options for every stage]}
shift
cd "$(dirname "$0")/.."
python=${PYTHON:-.venv/bin/python}
stage() {  # NAME METHOD ARGS...: train and export one stage, then make it findable by name
    local name=$1 method=$2
    shift 2
    "$python" -m i2pbench.methods.matr.pretrain "$out" --method "$method" --name "$name" --threads 1 --set val_fraction=0.05 --set val_max_samples=4 "$@"
    rm -rf "methods/matr/weights/$name" && cp -r "$out/weights/$name" methods/matr/weights/
}
stage synth-small matr "$@"
stage synth-small-long matr --set 'weights="synth-small"' --set epochs=16 --set lr=0.0005 --set lr_decay=0.88 --set num_workers=1 "$@"
stage synth-small-long-hgi2p hgi2p --set 'weights="synth-small-long"' --set epochs=4 --set lr=0.0003 --set lr_decay=0.9 \
    --set prior_noise_deg=5.0 --set prior_noise_m=0.1 --set num_workers=1 "$@"

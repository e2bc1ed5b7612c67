"""The switches and settings of the paper's ablation tables as functions of an `hgi2p` config: what a
report needs to put a measured variant in the right row or column (`reports/ablations.py`).

`PAPER_SETUP[key] = (config fields, value)`: the key of a protocol's `[[published]]` row (`switches`
E1..E3, criterion_I / criterion_II; `settings` beta, delta_rej, tau_rej, lambda_1), the config fields
that make it, and its value for a config mapping (the check mark or the printed setting). A criterion
is on when pruning is on and the criterion is enabled; tau_rej reads as the paper prints it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

TAU_REJ = {"top-k": "Adaptive (Top-K selection)", "fixed": "Fixed"}

PAPER_SETUP: dict[str, tuple[tuple[str, ...], Callable[[Mapping[str, Any]], Any]]] = {
    "E1": (("mp_paths",), lambda c: "E1" in c["mp_paths"]),
    "E2": (("mp_paths",), lambda c: "E2" in c["mp_paths"]),
    "E3": (("mp_paths",), lambda c: "E3" in c["mp_paths"]),
    "beta": (("beta",), lambda c: c["beta"]),
    "criterion_I": (("pruning", "criterion_1"), lambda c: c["pruning"] and c["criterion_1"]),
    "criterion_II": (("pruning", "criterion_2"), lambda c: c["pruning"] and c["criterion_2"]),
    "delta_rej": (("delta_rej",), lambda c: c["delta_rej"]),
    "tau_rej": (("tau_rej",), lambda c: TAU_REJ[c["tau_rej"]]),
    "lambda_1": (("lambda1",), lambda c: c["lambda1"]),
}

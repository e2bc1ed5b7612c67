"""The official 2D3D-MATR checkpoint: its file layout, its parameter names, and the map onto this
project's model (fidelity "official").

Layout (vision3d's engine, `torch.save`): a dict whose "model" entry is the state dict (keys perhaps
prefixed "module." when trained with DistributedDataParallel), beside "metadata", "optimizer" and so
on; a bare state dict is accepted too. It is read with `torch.load(weights_only=True)`: a file that
needs pickled code is refused, naming the file. The neighbour limits are not in it (the official
test.py recalibrates them on the training set; `fit` here does the same, or `neighbor_limits` is set).

Name map, official -> project (the rules of `RULES`, applied in order, first match wins):
    img_backbone.encoder1.{conv,norm}                  backbone2d.encoder.stem.{0,1}
    img_backbone.encoder{2,3,4}.j.{conv1,conv2,identity}.{conv,norm}
                                                       backbone2d.encoder.stages.{0,1,2}.j.{conv1,conv2,shortcut}.{0,1}
    img_backbone.decoder{4,3,2}_1.conv                 backbone2d.levels.{8,4,2}.lateral
    img_backbone.decoder{3,2}_2.0.{conv,norm}, .1.conv backbone2d.levels.{4,2}.refine.0.{0,1}, .refine.1
    img_backbone.decoder1_1.conv                       backbone2d.stem_skip
    img_backbone.decoder1_2.0.{conv,norm}, .1.conv     backbone2d.full.0.{0,1}, .full.1
    img_backbone.out_proj.conv                         backbone2d.out_proj
    pcd_backbone.encoder{s}_{b}.X                      backbone3d.stages.{s-1}.{b-1}.X  (mlp -> linear,
                                                       unary_shortcut -> shortcut, kernel_points -> kernel)
    pcd_backbone.decoder{1,2,3}.X, out_proj            backbone3d.decoders.{0,1,2}.X, out_proj
    transformer.{img,pcd}_emb_proj / _in_proj / out_proj  transformer.{img,pcd}_pos.proj / _in / out
    transformer.transformer.i.attention.attention.{q,k,v}_token_layer
                                                       transformer.layers.i.{q,k,v}
    transformer.transformer.i.attention.{linear,norm}  transformer.layers.i.{out,norm1}
    transformer.transformer.i.output.{expand,squeeze,norm}  transformer.layers.i.{ffn.0,ffn.2,norm2}
    img_pyramid.latent_{1,2,3}                         patch_pyramid.latent.{0,1,2}
    img_pyramid.downsample{1,2}.{conv1,conv2,identity}.{conv,norm}
                                                       patch_pyramid.down.{0,1}.{conv1,conv2,shortcut}.{0,1}
"""

from __future__ import annotations

import pickle
import re
from pathlib import Path

import torch
from torch import Tensor

_BLOCK = {"conv1": "conv1", "conv2": "conv2", "identity": "shortcut"}
_CONV_NORM = {"conv": "0", "norm": "1"}

RULES: list[tuple[str, str]] = [
    (r"img_backbone\.encoder1\.(conv|norm)\.", lambda m: f"backbone2d.encoder.stem.{_CONV_NORM[m[1]]}."),
    (r"img_backbone\.encoder([234])\.(\d+)\.(conv1|conv2|identity)\.(conv|norm)\.",
     lambda m: f"backbone2d.encoder.stages.{int(m[1]) - 2}.{m[2]}.{_BLOCK[m[3]]}.{_CONV_NORM[m[4]]}."),
    (r"img_backbone\.decoder([432])_1\.conv\.", lambda m: f"backbone2d.levels.{2 ** (int(m[1]) - 1)}.lateral."),
    (r"img_backbone\.decoder([32])_2\.0\.(conv|norm)\.", lambda m: f"backbone2d.levels.{2 ** (int(m[1]) - 1)}.refine.0.{_CONV_NORM[m[2]]}."),
    (r"img_backbone\.decoder([32])_2\.1\.conv\.", lambda m: f"backbone2d.levels.{2 ** (int(m[1]) - 1)}.refine.1."),
    (r"img_backbone\.decoder1_1\.conv\.", lambda m: "backbone2d.stem_skip."),
    (r"img_backbone\.decoder1_2\.0\.(conv|norm)\.", lambda m: f"backbone2d.full.0.{_CONV_NORM[m[1]]}."),
    (r"img_backbone\.decoder1_2\.1\.conv\.", lambda m: "backbone2d.full.1."),
    (r"img_backbone\.out_proj\.conv\.", lambda m: "backbone2d.out_proj."),
    (r"pcd_backbone\.encoder(\d)_(\d)\.", lambda m: f"backbone3d.stages.{int(m[1]) - 1}.{int(m[2]) - 1}."),
    (r"pcd_backbone\.decoder(\d)\.", lambda m: f"backbone3d.decoders.{int(m[1]) - 1}."),
    (r"pcd_backbone\.out_proj\.", lambda m: "backbone3d.out_proj."),
    (r"transformer\.(img|pcd)_emb_proj\.", lambda m: f"transformer.{m[1]}_pos.proj."),
    (r"transformer\.(img|pcd)_in_proj\.", lambda m: f"transformer.{m[1]}_in."),
    (r"transformer\.out_proj\.", lambda m: "transformer.out."),
    (r"transformer\.transformer\.(\d+)\.attention\.attention\.([qkv])_token_layer\.", lambda m: f"transformer.layers.{m[1]}.{m[2]}."),
    (r"transformer\.transformer\.(\d+)\.attention\.linear\.", lambda m: f"transformer.layers.{m[1]}.out."),
    (r"transformer\.transformer\.(\d+)\.attention\.norm\.", lambda m: f"transformer.layers.{m[1]}.norm1."),
    (r"transformer\.transformer\.(\d+)\.output\.(expand|squeeze|norm)\.",
     lambda m: f"transformer.layers.{m[1]}.{ {'expand': 'ffn.0', 'squeeze': 'ffn.2', 'norm': 'norm2'}[m[2]] }."),
    (r"img_pyramid\.latent_(\d)\.", lambda m: f"patch_pyramid.latent.{int(m[1]) - 1}."),
    (r"img_pyramid\.downsample(\d)\.(conv1|conv2|identity)\.(conv|norm)\.",
     lambda m: f"patch_pyramid.down.{int(m[1]) - 1}.{_BLOCK[m[2]]}.{_CONV_NORM[m[3]]}."),
]  # fmt: skip
_LEAVES = {"mlp.": "linear.", "unary_shortcut.": "shortcut.", "kernel_points": "kernel"}


def project_name(name: str) -> str:
    """The project's state-dict name of an official one (module docstring); KeyError if none maps it."""
    for pattern, target in RULES:
        if m := re.match(pattern, name):
            rest = name[m.end() :]
            if name.startswith("pcd_backbone"):
                for old, new in _LEAVES.items():
                    rest = rest.replace(old, new)
            return target(m) + rest
    raise KeyError(f"no project name for the official parameter {name!r}")


def project_state(official: dict[str, Tensor]) -> dict[str, Tensor]:
    """The official state dict under the project's names."""
    return {project_name(name): value for name, value in official.items()}


def read_official_checkpoint(path: str | Path) -> dict[str, Tensor]:
    """The model state dict of an official checkpoint file (module docstring), float tensors as float32."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such official 2D3D-MATR checkpoint")
    try:
        stored = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as error:
        raise ValueError(f"{path}: refused, the checkpoint needs pickled code to load (only weights-only files are read): {error}") from None
    state = stored.get("model", stored) if isinstance(stored, dict) else None
    if not isinstance(state, dict) or not all(isinstance(v, Tensor) for v in state.values()):
        raise ValueError(f"{path}: not a 2D3D-MATR checkpoint (expected a state dict, or a dict with one under 'model')")
    return {k.removeprefix("module."): v.float() if v.is_floating_point() else v for k, v in state.items()}

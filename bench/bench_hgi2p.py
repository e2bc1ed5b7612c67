"""Benchmark of the `hgi2p` method against `matr` (untrained weights unless said: the cost does not depend on them).

Subcommands (each case in its own spawned process, medians over the repeats after one warm-up):
- `latency`: per-stage milliseconds of matr, hgi2p-noprune and hgi2p (HC-pruning's region pose by OpenCV's
  USAC, the default, or by P3P RANSAC as the demo; the query's slic at its default working resolution, or
  at a quarter of the image's size, `segmenter_downscale = 4`), with one set of weights, on synthetic rooms with slic segments,
  for the `tiny` preset at 160x120 / 6e3 points and at 640x480 / 3e4 points, and `--paper` for the paper
  preset at 640x480 / 3e4 points (meant for a GPU); the graph's share: (MP-mining + HE-adapting +
  HC-pruning) / matr's total, with and without the query image's segmentation.
- `he`: HE-adapting's region self-attention, batched (one padded, chunked attention) against the
  demo's per-region loop, at the tiny and paper token counts; the outputs are checked equal.
- `mp`: MP-mining time and peak memory at M = N = 32, 64, 128 for "full" (chunked SDPA over M*N tokens)
  and "axial" attention, inference (no grad) and one training step (forward + backward). Peak memory:
  the rise of the process's peak RSS over the case (CPU) or the peak allocated GPU memory.
- `demo RUN`: a finished demo RUN with hgi2p, hgi2p-noprune and matr rows: IR, RR, FMR and edge
  precision from its summary.json side by side, correspondences per sample from its results, and the
  edge precision of the prior mask alone (every masked region pair called an edge: the base rate).
- `ordering DATA --out RUN [--models STORE] [--heldout SCENES]`: the paper's ordering on the demo
  protocol (identity-prior, matr, hgi2p, hgi2p-noprune, and the E1 / E1+E2 rows of Table 7) with the
  store's trained weights (what it lacks is trained, the tiny preset: minutes a model), checked against
  issue 21 (hgi2p RR >= matr RR + 0.05, noprune >= matr, both above identity-prior, E1-E3 precision >=
  the prior mask's base rate + 0.05 and above E1-only), and Table 7's layout beside the printed rows;
  `--heldout` scenes are left out of training and tested on every sample.
- `edges`: hgi2p's tiny preset trained for `--epochs` on MATR's reference room (slic segments); on the
  held-out sequences at a 5 deg / 10 cm prior: the edge precision of the predicted edges, of the best
  predicted edge of each 2D segment, of the prior mask alone and of the nearest projected 3D centre of each
  2D segment (geometry alone), with edges per sample and the IR; `--set KEY=JSON` changes a config field
  (e.g. `edge_loss='"paper"'`, `mp_paths='["E1"]'`).

Run: .venv/bin/python bench/bench_hgi2p.py latency|he|mp [--device cpu] [--threads 1]
     .venv/bin/python bench/bench_hgi2p.py demo /tmp/hg-demo/run
     .venv/bin/python bench/bench_hgi2p.py ordering /tmp/hg-demo/data --out /tmp/hg-order [--models STORE] [--heldout room02]
     .venv/bin/python bench/bench_hgi2p.py edges --epochs 60 [--set edge_loss='"paper"']
Prints tables, asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import resource
import tempfile
import time
from pathlib import Path

import numpy as np
from tabulate import tabulate

MATR_STAGES = ("preprocess", "backbones", "coarse_matching", "fine_matching")
GRAPH_STAGES = ("mp_mining", "he_adapting", "hc_pruning")
CASES = [("tiny", 160, 120, 6000), ("tiny", 640, 480, 30000)]
PAPER_CASE = ("paper", 640, 480, 30000)
SWEEP = (0.02, 0.05, 0.1, 0.2)  # edges: raw E^ thresholds also scored (those under the config's edge_threshold are not predicted)


def make_data(root: Path, width: int, height: int, points: int) -> Path:
    """One synthetic room (8 frames, 4-frame fragments) prepared at width x height with slic segments."""
    from i2pbench.convert import CONVERTERS, PrepareConfig
    from i2pbench.convert.pipeline import prepare
    from i2pbench.segment import annotator_factory
    from i2pbench.synth import synthesize

    raw = root / "raw"
    if not raw.exists():
        synthesize(raw, "7scenes", scenes=1, frames=8, seed=0)
    out = root / f"data_{width}x{height}_{points}"
    config = PrepareConfig(fragment_frames=4, stride=2, width=width, height=height, voxel=0.01, max_points=points, segmenter="slic")
    prepare(CONVERTERS.get("7scenes")(raw), out, config, None, progress=False, annotator=annotator_factory("slic"))
    return out


def peak_mb(device: str) -> float:
    """Peak resident memory of this process (CPU) or peak allocated GPU memory, in MB."""
    if device.startswith("cuda"):
        import torch

        return torch.cuda.max_memory_allocated() / 2**20
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _threads(threads: int) -> int:
    import torch

    if threads:
        torch.set_num_threads(threads)
    return torch.get_num_threads()


def latency_case(args: tuple) -> dict:
    """Median stage seconds of the three rows on one prepared data set (in a fresh process)."""
    preset, data, device, repeats, threads = args
    import torch

    from i2pbench.geometry import perturb_pose
    from i2pbench.method import SampleView, view_fields
    from i2pbench.methods.hgi2p import HgI2P, HgI2PConfig
    from i2pbench.methods.matr import Matr, MatrConfig
    from i2pbench.reader import SampleReader

    _threads(threads)
    samples = list(SampleReader(data))
    hg = {"preset": preset, "fine_threshold": 0.0, "prior_noise_deg": 5.0, "prior_noise_m": 0.1}
    rows = {
        "matr": Matr(MatrConfig(preset=preset, fine_threshold=0.0)),
        "hgi2p-noprune": HgI2P(HgI2PConfig(**hg, pruning=False)),
        "hgi2p": HgI2P(HgI2PConfig(**hg)),
        "hgi2p (p3p)": HgI2P(HgI2PConfig(**hg, pnp_solver="p3p")),
        "hgi2p (slic /4)": HgI2P(HgI2PConfig(**hg, segmenter_downscale=4)),
    }
    torch.manual_seed(0)
    graph = rows["hgi2p"].recipe.model(rows["hgi2p"].config).to(device).eval()
    state = graph.state_dict()
    for label, method in rows.items():  # one set of weights: matr's are the MATR part of hgi2p's
        method.device = device
        method.model = method.recipe.model(method.config).to(device).eval()
        method.model.load_state_dict({k: v for k, v in state.items() if k in method.model.state_dict()})
    times: dict[str, dict[str, list[float]]] = {label: {} for label in rows}
    for k in range(repeats + 1):  # the rows interleaved, so that a shared machine's load hits them alike
        s = samples[k % len(samples)]
        prior = perturb_pose(s.T_cam_from_cloud, 5.0, 0.1, np.random.default_rng(k))
        for label, method in rows.items():
            timings = method.predict(SampleView(view_fields(s, {"segments"})), prior).timings
            if k:
                for stage, seconds in timings.items():
                    times[label].setdefault(stage, []).append(seconds)
    out = {label: {stage: float(np.median(v)) for stage, v in stages.items()} for label, stages in times.items()}
    out["regions"] = [int(samples[0].seg2d.max()), int(len(np.unique(samples[0].seg3d[samples[0].seg3d >= 0])))]
    out["points"] = int(len(samples[0].points))
    return out


def latency(args: argparse.Namespace) -> None:
    cases = CASES + ([PAPER_CASE] if args.paper else [])
    context = multiprocessing.get_context("spawn")
    table = []
    with tempfile.TemporaryDirectory() as tmp:
        for preset, width, height, points in cases:
            data = make_data(Path(tmp), width, height, points)
            with context.Pool(1) as pool:
                r = pool.apply(latency_case, ((preset, data, args.device, args.repeats, args.threads),))
            matr_total = sum(r["matr"].values())
            for label in ("matr", "hgi2p-noprune", "hgi2p", "hgi2p (p3p)", "hgi2p (slic /4)"):
                st = r[label]
                own = sum(v for k, v in st.items() if k != "segmentation")
                graph = sum(st.get(k, 0.0) for k in GRAPH_STAGES)
                row = [f"{preset} @ {width}x{height}, {r['points']} pts, M/N {r['regions'][0]}/{r['regions'][1]}", label]
                row += [1000 * st.get(k, np.nan) for k in ("segmentation", *MATR_STAGES, *GRAPH_STAGES)]
                row += [1000 * own, 1000 * (own + st.get("segmentation", 0.0)), 100 * graph / matr_total]
                table.append(row)
    headers = ["case", "row", "segm.", *MATR_STAGES, *GRAPH_STAGES, "total w/o segm.", "total", "graph % of matr"]
    print(f"device {args.device}, {args.threads or 'default'} torch threads, medians of {args.repeats} predictions, untrained weights, fine_threshold 0")
    print(tabulate(table, headers, floatfmt=".1f"))


def he_case(args: tuple) -> dict:
    """Batched and looped region self-attention on `tokens` tokens in `regions` regions of uneven sizes."""
    tokens, regions, dim, device, repeats, threads = args
    import torch

    from i2pbench.methods.hgi2p.he_adapting import RegionSelfAttention

    _threads(threads)
    torch.manual_seed(0)
    layer = RegionSelfAttention(dim, 0.1, 1 << 24).to(device)
    sizes = np.random.default_rng(0).dirichlet(np.full(regions, 2.0)) * tokens
    region = torch.from_numpy(np.repeat(np.arange(regions), np.maximum(sizes.astype(int), 1))[:tokens]).to(device)
    region = region[torch.randperm(len(region), device=device)]
    feats, messages = torch.randn(len(region), dim, device=device), torch.randn(regions, dim, device=device)
    out, seconds = {}, {}
    with torch.no_grad():
        for name, fn in (("batched", layer.forward), ("loop", layer.loop)):
            runs = []
            for k in range(repeats + 1):
                if device.startswith("cuda"):
                    torch.cuda.synchronize()
                start = time.perf_counter()
                out[name] = fn(feats, region, messages)
                if device.startswith("cuda"):
                    torch.cuda.synchronize()
                if k:
                    runs.append(time.perf_counter() - start)
            seconds[name] = float(np.median(runs))
    largest = int(torch.bincount(region).max())
    return {**seconds, "equal": bool(torch.allclose(out["batched"], out["loop"], atol=1e-5)), "largest": largest}


def he(args: argparse.Namespace) -> None:
    cases = [("tiny: 80x60 matched pixels, 40 regions, c 32", 4800, 40, 32), ("tiny: 3000 points, 12 regions, c 32", 3000, 12, 32),
             ("paper: 320x240 matched pixels, 50 regions, c 128", 76800, 50, 128), ("paper: 30000 points, 60 regions, c 128", 30000, 60, 128)]  # fmt: skip
    context = multiprocessing.get_context("spawn")
    rows = []
    for label, tokens, regions, dim in cases:
        with context.Pool(1) as pool:
            r = pool.apply(he_case, ((tokens, regions, dim, args.device, args.repeats, args.threads),))
        rows.append([label, r["largest"], 1000 * r["batched"], 1000 * r["loop"], r["loop"] / r["batched"], r["equal"]])
    print(f"device {args.device}, {args.threads or 'default'} torch threads, medians of {args.repeats}")
    print(tabulate(rows, ["case", "largest region", "batched ms", "loop ms", "loop / batched", "equal"], floatfmt=".1f"))


def mp_case(args: tuple) -> dict:
    """MP-mining at M = N = size: inference and one training step, time and peak memory rise."""
    size, attention, train, device, repeats, threads = args
    import torch
    import torch.nn.functional as F

    from i2pbench.methods.hgi2p.graph import affinities
    from i2pbench.methods.hgi2p.mp_mining import MPMining

    _threads(threads)
    torch.manual_seed(0)
    mining = MPMining(("E1", "E2", "E3"), 32, 4, attention, 1 << 22).to(device)
    v2d = F.normalize(torch.randn(size, 128, device=device), dim=1).requires_grad_(train)
    v3d = F.normalize(torch.randn(size, 128, device=device), dim=1)
    mask = (torch.rand(size, size, device=device) > 0.5).float()
    if device.startswith("cuda"):
        torch.cuda.reset_peak_memory_stats()
    before = peak_mb(device)
    runs = []
    for k in range(repeats + 1):
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        start = time.perf_counter()
        with torch.set_grad_enabled(train):
            edges = mining(affinities(v2d, v3d, None, None, mask, 1.6, 0.016, positions=False), mask)
            if train:
                edges.square().sum().backward()
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        if k:
            runs.append(time.perf_counter() - start)
    return {"ms": 1000 * float(np.median(runs)), "mb": peak_mb(device) - (0.0 if device.startswith("cuda") else before)}


def mp(args: argparse.Namespace) -> None:
    context = multiprocessing.get_context("spawn")
    rows = []
    for size in (32, 64, 128):
        for attention in ("full", "axial"):
            row = [size, size * size, attention]
            for train in (False, True):
                with context.Pool(1) as pool:
                    r = pool.apply(mp_case, ((size, attention, train, args.device, args.repeats, args.threads),))
                row += [r["ms"], r["mb"]]
            rows.append(row)
    print(f"device {args.device}, {args.threads or 'default'} torch threads, medians of {args.repeats}; peak MB: rise of the peak RSS (CPU) or peak allocated (CUDA)")
    print(tabulate(rows, ["M = N", "pair tokens", "attention", "inference ms", "inference peak MB", "train step ms", "train step peak MB"], floatfmt=".1f"))


def demo(args: argparse.Namespace) -> None:
    """IR, RR, FMR and edge precision (the run's summary, main cell) and the mean correspondences per
    sample (its results at the main prior level) of every row of a demo RUN, side by side."""
    import pandas as pd

    run = Path(args.run)
    summary = json.loads((run / "summary.json").read_text())
    results = pd.read_parquet(run / "results.parquet", columns=["method", "prior_level", "n_corr"])
    n_corr = results[results["prior_level"] == "main"].groupby("method")["n_corr"].mean()
    rows = []
    for label, entry in summary["methods"].items():
        overall = next(iter(entry["cells"].values()))["overall"]
        rows.append([label, overall.get("IR"), overall.get("RR"), overall.get("FMR"), n_corr.get(label), overall.get("edge_precision")])
    print(tabulate(rows, ["row", "IR", "RR", "FMR", "correspondences", "edge precision"], floatfmt=".3f", missingval="-"))
    print(f"edge precision of every pair the prior mask keeps (what MP-mining selects from): {_mask_precision(run):.3f}")


def _mask_precision(run: Path, scenes: list[str] | None = None, splits: tuple[str, ...] = ("test",)) -> float:
    """The scene-then-mean edge precision of calling every pair in hgi2p's prior mask an edge, at the
    run's main prior level (the base rate MP-mining's edges are compared with), over the `splits` of
    `scenes` (None = every scene)."""
    from i2pbench.config import from_mapping
    from i2pbench.jobs import prior_for
    from i2pbench.methods.hgi2p import HgI2PConfig
    from i2pbench.metrics import edge_precision
    from i2pbench.protocol import load_protocol
    from i2pbench.reader import SampleReader

    config = json.loads((run / "config.json").read_text())
    cfg = from_mapping(HgI2PConfig, config["run"]["methods"]["hgi2p"]["config"], "hgi2p row")
    protocol = load_protocol(config["run"]["protocol"]["name"])
    per_scene: dict[str, list[float]] = {}
    for s in SampleReader(config["data"], splits=list(splits)):
        if scenes is not None and s.scene not in scenes:
            continue
        regions = masked_regions(s, prior_for(s, protocol.prior.main, protocol.prior.seed), cfg)
        per_scene.setdefault(s.scene, []).append(edge_precision(mask_edges(regions), s.edges))
    return float(np.mean([np.nanmean(v) for v in per_scene.values()]))


def masked_regions(sample, prior: np.ndarray, cfg):
    """hgi2p's regions (`regions.Regions`, with the prior mask) of `sample` under `prior`."""
    from i2pbench.geometry import seed_for
    from i2pbench.methods.hgi2p.data import prepare_hg_pair

    rng = np.random.default_rng(seed_for(sample.sample_id, cfg.seed))
    return prepare_hg_pair(sample.image, sample.points, sample.colors, sample.seg2d, sample.seg3d, sample.intrinsics, prior, cfg, rng).regions


def mask_edges(regions) -> np.ndarray:
    """Every (2D, 3D) region pair inside the prior mask as an edge array, scored by how near the 3D
    centre projects to the 2D centre (`best_per_segment` then keeps the nearest of each 2D segment)."""
    from i2pbench.sample import edges_array

    rows, cols = np.nonzero(regions.mask)
    closeness = -np.linalg.norm(regions.centres_2d[rows] - regions.projected_3d[cols], axis=1)
    return edges_array(regions.ids_2d[rows], regions.ids_3d[cols], closeness.astype(np.float32))


def best_per_segment(edges: np.ndarray) -> np.ndarray:
    """The highest-scored edge of each 2D segment."""
    order = np.lexsort((-edges["iou"], edges["i"]))
    ranked = edges[order]
    return ranked[np.unique(ranked["i"], return_index=True)[1]]


def edges(args: argparse.Namespace) -> None:
    """Held-out edge precision of a trained tiny hgi2p against the prior mask's base rate."""
    from i2pbench.config import from_mapping
    from i2pbench.geometry import perturb_pose, seed_for
    from i2pbench.method import FitConfig, SampleView, view_fields
    from i2pbench.methods.hgi2p import HgI2P, HgI2PConfig
    from i2pbench.methods.matr.reference import make_reference_data
    from i2pbench.metrics import edge_precision, inlier_ratio_3d
    from i2pbench.reader import SampleReader

    _threads(args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        data = make_reference_data(Path(tmp) / "reference", segmenter="slic")
        train, test = list(SampleReader(data, splits=["train"])), list(SampleReader(data, splits=["test"]))
        values = {"epochs": args.epochs, "prior_noise_deg": 5.0, "prior_noise_m": 0.1, "val_max_samples": 1, **dict(args.set)}
        cfg = from_mapping(HgI2PConfig, values, "bench")
        method = HgI2P(cfg)
        start = time.perf_counter()
        method.fit(train, FitConfig(protocol="bench", cell="hgi2p"), Path(tmp) / "model")
        seconds = time.perf_counter() - start
        found: dict[str, list[tuple[float, int]]] = {
            "predicted edges (E^ >= edge_threshold)": [], "every pair in the prior mask (base rate)": [],
            "the best predicted edge of each 2D segment": [], "the nearest projected 3D centre of each 2D segment (geometry alone)": [],
        }  # fmt: skip
        irs = []
        for s in test:
            prior = perturb_pose(s.T_cam_from_cloud, 5.0, 0.1, np.random.default_rng(seed_for(s.sample_id, 7)))
            p = method.predict(SampleView(view_fields(s, {"segments"})), prior)
            irs.append(inlier_ratio_3d(p.pixels, p.points, s.depth_m, s.intrinsics, s.T_cam_from_cloud, 0.05) if len(p.pixels) else 0.0)
            masked = mask_edges(masked_regions(s, prior, cfg))
            for name, chosen in zip(found, (p.edges, masked, best_per_segment(p.edges), best_per_segment(masked))):
                found[name].append((edge_precision(chosen, s.edges), len(chosen)))
            for t in SWEEP:
                chosen = p.edges[p.edges["iou"] >= t]
                found.setdefault(f"predicted edges at E^ >= {t}", []).append((edge_precision(chosen, s.edges), len(chosen)))
    print(f"hgi2p tiny, {dict(args.set) or 'defaults'}, {args.epochs} epochs on {len(train)} training samples ({seconds:.0f} s); {len(test)} held-out samples at 5 deg / 10 cm; IR (5 cm) {np.mean(irs):.3f}")
    rows = [[name, np.nanmean([v for v, _ in values]), np.mean([n for _, n in values])] for name, values in found.items()]
    print(tabulate(rows, ["edges", "edge precision", "edges per sample"], floatfmt=".3f"))


ORDERING_ROWS = [  # the rows of `ordering`: (label, method, config over the protocol's [methods.*])
    ("identity-prior", "identity-prior", {}),
    ("matr", "matr", {}),
    ("hgi2p", "hgi2p", {}),
    ("hgi2p-noprune", "hgi2p", {"pruning": False}),
    ("hgi2p-e1", "hgi2p", {"pruning": False, "mp_paths": ["E1"]}),
    ("hgi2p-e12", "hgi2p", {"pruning": False, "mp_paths": ["E1", "E2"]}),
]
TABLE_7 = {"hgi2p-e1": ("E1",), "hgi2p-e12": ("E1", "E2"), "hgi2p-noprune": ("E1", "E2", "E3")}


def ordering_protocol(heldout: list[str], scenes: list[str]):
    """The demo protocol at its main prior level only (no prior sweep); with `heldout` scenes its cell
    trains on the other scenes' train split and also tests on every sample of the held-out scenes (test
    label `held-out <scene>`)."""
    import dataclasses

    from i2pbench.protocol import Cell, Selection, TestSet, load_protocol

    demo = load_protocol("demo")
    demo = dataclasses.replace(demo, prior=dataclasses.replace(demo.prior, sweep=[]))
    if not heldout:
        return demo
    seen = [s for s in scenes if s not in heldout]
    [cell] = demo.cells
    tests = [TestSet("7scenes", scene, scene) for scene in seen] + [TestSet("7scenes", s, f"held-out {s}", ["train", "test"]) for s in heldout]
    return dataclasses.replace(demo, cells=[Cell(cell.name, [Selection("7scenes", seen, ["train"])], tests, cell.label)])


def scene_means(results, group: str) -> dict[str, dict[str, float]]:
    """Per method: IR, RR, FMR and edge precision of the `group` test sets (the scene means, then their
    mean), at the main prior level."""
    main = results[(results["prior_level"] == "main") & (results["test"].str.startswith("held-out") == (group == "held-out"))]
    per_scene = main.groupby(["method", "scene"])[["IR", "RR", "FMR", "edge_precision"]].mean()
    return per_scene.groupby("method").mean().to_dict("index")


def ordering(args: argparse.Namespace) -> None:
    """The paper's ordering on the demo protocol: RR of identity-prior, matr, hgi2p-noprune and hgi2p (the
    checks of issue 21), Table 7's layout (E1 / E1+E2 / E1-E3, Precision against the prior mask's base rate),
    on the demo's test rooms and on held-out rooms; trains what the model store lacks."""
    import pandas as pd

    from i2pbench.protocol import load_protocol
    from i2pbench.reader import SampleReader
    from i2pbench.runner import run_benchmark

    scenes = sorted({s.scene for s in SampleReader(args.run)})
    heldout = [s for s in args.heldout.split(",") if s]
    protocol = ordering_protocol(heldout, scenes)
    budget = {"epochs": args.train_epochs} if args.train_epochs else {}  # the same for matr and hgi2p
    rows = [(label, method, config | (budget if method in ("matr", "hgi2p") else {})) for label, method, config in ORDERING_ROWS]
    out = Path(args.out)
    run_benchmark(protocol, args.run, out, rows, models=args.models, device=args.device)
    results = pd.read_parquet(out / "results.parquet")
    seen = [s for s in scenes if s not in heldout]
    paper = {(tuple(k for k, on in r.switches.items() if on), r.metric): r.values["AVG"] for r in load_protocol("ablation-office").published if r.table.startswith("Table 7")}
    for group in ("demo", "held-out") if heldout else ("demo",):
        found = scene_means(results, group)
        base = _mask_precision(out, heldout, ("train", "test")) if group == "held-out" else _mask_precision(out, seen)
        print(f"\n{group} rooms: IR, RR, FMR, edge precision (scene means, then the mean); prior mask base rate {base:.3f}")
        print(tabulate([[label, *(found.get(label, {}).get(k, np.nan) for k in ("IR", "RR", "FMR", "edge_precision"))] for label, _, _ in rows],
                       ["row", "IR", "RR", "FMR", "edge precision"], floatfmt=".3f"))  # fmt: skip
        rr = {label: found.get(label, {}).get("RR", np.nan) for label, _, _ in rows}
        precision = {label: found.get(label, {}).get("edge_precision", np.nan) for label in TABLE_7}
        checks = {
            "hgi2p RR >= matr RR + 0.05": rr["hgi2p"] >= rr["matr"] + 0.05,
            "hgi2p-noprune RR >= matr RR": rr["hgi2p-noprune"] >= rr["matr"],
            "matr and hgi2p RR > identity-prior RR": min(rr["matr"], rr["hgi2p"]) > rr["identity-prior"],
            "E1-E3 precision >= base rate + 0.05": precision["hgi2p-noprune"] >= base + 0.05,
            "E1-E3 precision > E1-only precision": precision["hgi2p-noprune"] > precision["hgi2p-e1"],
        }
        print(tabulate([[name, "yes" if ok else "no"] for name, ok in checks.items()], ["issue 21 ordering", "holds"]))
        table = [[*("✓" if k in paths else "" for k in ("E1", "E2", "E3")), precision[label], found.get(label, {}).get("IR", np.nan), rr[label],
                  *(paper.get((paths, m), np.nan) for m in ("edge_precision", "IR", "RR"))] for label, paths in TABLE_7.items()]  # fmt: skip
        print(f"Table 7 layout ({group} rooms, without HC-pruning; printed = the paper's office ablation):")
        print(tabulate(table, ["E1", "E2", "E3", "Precision", "IR", "RR", "printed Precision", "printed IR", "printed RR"], floatfmt=".3f"))


def setting(text: str) -> tuple[str, object]:
    """KEY=JSON -> (key, value) for `--set`."""
    key, _, value = text.partition("=")
    return key, json.loads(value)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=("latency", "he", "mp", "demo", "edges", "ordering"))
    parser.add_argument("run", nargs="?", help="demo: the RUN folder; ordering: the demo's data root")
    parser.add_argument("--out", help="ordering: the RUN folder to write (a rerun resumes it)")
    parser.add_argument("--models", help="ordering: the model store with the trained weights (default OUT/models; what it lacks is trained)")
    parser.add_argument("--train-epochs", type=int, default=0, help="ordering: training epochs of matr and hgi2p (0 = the demo protocol's 20)")
    parser.add_argument("--heldout", default="", help="ordering: comma-separated scenes left out of training and tested on every sample")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (0 = torch's default)")
    parser.add_argument("--paper", action="store_true", help="latency: also the paper preset (meant for a GPU)")
    parser.add_argument("--epochs", type=int, default=60, help="edges: training epochs")
    parser.add_argument("--set", action="append", type=setting, default=[], metavar="KEY=JSON", help="edges: an HgI2PConfig field, e.g. edge_loss='\"paper\"' (repeatable)")
    args = parser.parse_args()
    {"latency": latency, "he": he, "mp": mp, "demo": demo, "edges": edges, "ordering": ordering}[args.what](args)


if __name__ == "__main__":
    main()

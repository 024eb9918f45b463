"""Training throughput of every study against its FLOP bound on this CPU: ``python -m benchmarks.training``.

Per study model, at the paper's batch size:

- ``groups``: models trained together (G seeds, ``training.grouped``); the TX60 models are measured grouped as the
  study trains them (G = 3) and with one seed (G = 1), beside ``nn``: one ordinary ``RecurrentClassifier``
  (``nn.GRU`` / ``nn.LSTM``) trained by a plain loop, the ungrouped training of one seed;
- ``samples_per_s``: training samples per second of the study's own training function, member-samples for a group
  (G models on a batch each count G batches; one short epoch on synthetic inputs of the real shapes; validation
  kept negligible);
- ``flop_per_sample``: forward + backward FLOPs of one training (member-)sample (``torch.utils.flop_counter``:
  matmuls and convolutions, which is where the arithmetic is; ``nn.LSTM`` layers, one fused op on the CPU, counted
  from their sizes);
- ``bound_samples_per_s``: the FLOP bound: every matmul / convolution of one training step (of the whole group)
  replayed alone at its own shapes (so at this CPU's measured rate for exactly those shapes,
  ``gemm_gflops_at_shapes``), summed, and nothing else (no elementwise ops, no optimiser, no Python); ``ratio`` =
  bound / measured (1 = at the bound);
- ``s_per_epoch``: one epoch of every member over the study dataset's training samples (``n_train``: windows or
  records of the train split under ``data/``, an upper bound for the TX60 before its purity filter), i.e.
  ``groups * n_train / samples_per_s``.

``peak_gemm_gflops`` is a 1024 x 1024 x 1024 float32 matmul, the CPU's best case. The machine may be shared:
every number is a short burst, and the load average at the start is recorded.

Examples:
    python -m benchmarks.training                   # every study, 1 torch thread
    python -m benchmarks.training --threads 1,2 --studies gru_classifier_gru,gru_classifier_lstm
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils.flop_counter import FlopCounterMode, flop_registry

STUDIES = ("gru_classifier_gru", "gru_classifier_lstm", "lstm_twin", "point_machine_cnn", "point_machine_lstm",
           "point_machine_cnn_lstm")


# ------------------------------------------------------------------------------------------- GEMM replay


class _Recorder(TorchDispatchMode):
    """Records every op that carries FLOPs (matmuls, convolutions) with its arguments' shapes and strides."""

    def __init__(self) -> None:
        super().__init__()
        self.ops: list[tuple[Any, tuple, dict]] = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):  # noqa: ANN001 (torch's protocol)
        kwargs = kwargs or {}
        if func._overloadpacket in flop_registry:
            self.ops.append((func, _spec(args), _spec(kwargs)))
        return func(*args, **kwargs)


def _spec(value: Any) -> Any:
    if isinstance(value, torch.Tensor):
        return ("tensor", tuple(value.shape), tuple(value.stride()), value.dtype)
    if isinstance(value, tuple | list):
        return type(value)(_spec(v) for v in value)
    if isinstance(value, dict):
        return {k: _spec(v) for k, v in value.items()}
    return value


def _materialise(spec: Any) -> Any:
    if isinstance(spec, tuple) and len(spec) == 4 and spec[0] == "tensor":
        return torch.empty_strided(spec[1], spec[2], dtype=spec[3]).normal_() if spec[3].is_floating_point else \
            torch.zeros(spec[1], dtype=spec[3])
    if isinstance(spec, tuple | list):
        return type(spec)(_materialise(v) for v in spec)
    if isinstance(spec, dict):
        return {k: _materialise(v) for k, v in spec.items()}
    return spec


def _time(call: Callable[[], Any], min_seconds: float = 0.05) -> float:
    """Median seconds of one call (repeated for at least ``min_seconds``, 5 rounds)."""
    call()
    rounds = []
    for _ in range(5):
        n, started = 0, time.perf_counter()
        while True:
            call()
            n += 1
            if time.perf_counter() - started >= min_seconds / 5:
                break
        rounds.append((time.perf_counter() - started) / n)
    return float(np.median(rounds))


def _lstm_gemms(model: nn.Module, step: Callable[[], None]) -> list[tuple[int, int, int]]:
    """The (m, k, n) matmuls of every LSTM layer in one training step (forward, input and weight gradients).

    On the CPU an LSTM runs as one fused oneDNN op the FLOP counter does not see (an ``nn.LSTM``, or each member of a
    ``training.grouped.GroupedLSTM``); its arithmetic is the input projection of the whole sequence,
    (B*T, in) x (in, 4h), and one (B, h) x (h, 4h) per step, each done three times (forward, gradient of the input,
    gradient of the weights).
    """
    from training.grouped import GroupedLSTM

    shapes: list[tuple[int, int, int]] = []

    def hook(module: nn.LSTM, inputs: tuple) -> None:
        b, t = inputs[0].shape[:2] if module.batch_first else inputs[0].shape[1::-1]
        for layer in range(module.num_layers):
            width = module.input_size if layer == 0 else module.hidden_size
            shapes.extend([(b * t, width, 4 * module.hidden_size)] * 3)
            shapes.extend([(b, module.hidden_size, 4 * module.hidden_size)] * (3 * t))

    def grouped_hook(module: GroupedLSTM, inputs: tuple) -> None:
        groups, b, t = inputs[0].shape[:3]
        shapes.extend([(b * t, module.input_size, 4 * module.hidden_size)] * (3 * groups))
        shapes.extend([(b, module.hidden_size, 4 * module.hidden_size)] * (3 * t * groups))

    handles = [m.register_forward_pre_hook(hook) for m in model.modules() if isinstance(m, nn.LSTM)]
    handles += [m.register_forward_pre_hook(grouped_hook) for m in model.modules() if isinstance(m, GroupedLSTM)]
    step()
    for h in handles:
        h.remove()
    return shapes


def step_bound(step: Callable[[], None], model: nn.Module) -> dict[str, float]:
    """FLOPs of one training step and the time its matmuls / convolutions take replayed alone at their shapes."""
    lstm = _lstm_gemms(model, step)
    counter = FlopCounterMode(display=False)
    with counter:
        step()
    recorder = _Recorder()
    with recorder:
        step()
    unique: dict[str, tuple[Any, tuple, dict, int]] = {}
    for func, args, kwargs in recorder.ops:
        key = repr((func, args, kwargs))
        unique[key] = (func, args, kwargs, unique[key][3] + 1 if key in unique else 1)
    seconds = 0.0
    with torch.no_grad():
        for func, args, kwargs, count in unique.values():
            a, k = _materialise(args), _materialise(kwargs)
            seconds += count * _time(lambda f=func, a=a, k=k: f(*a, **k), 0.02)
        for (m, k, n), count in {s: lstm.count(s) for s in set(lstm)}.items():
            a, b = torch.randn(m, k), torch.randn(k, n)
            seconds += count * _time(lambda a=a, b=b: a @ b, 0.02)
    flops = counter.get_total_flops() + sum(2 * m * k * n for m, k, n in lstm)
    return {"flop_per_step": float(flops), "gemm_seconds_per_step": seconds,
            "gemm_gflops_at_shapes": flops / seconds / 1e9 if seconds else float("nan"),
            "n_gemm_ops": len(recorder.ops) + len(lstm)}


def peak_gemm_gflops(n: int = 1024) -> float:
    """float32 n x n x n matmul rate, GFLOP/s."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    return 2 * n**3 / _time(lambda: a @ b, 0.3) / 1e9


# --------------------------------------------------------------------------------------------- studies


def _n_train(path: str, span: int, windows: bool) -> int | None:
    """Training samples of a dataset under data/: windows of ``span`` steps per train run, or the train runs."""
    if not (Path(path) / "manifest.json").exists():
        return None
    from dtsim.data import ShardDataset

    runs = ShardDataset(path, split="train").runs
    return int(np.maximum(runs["n_steps"] - span + 1, 0).sum()) if windows else int(runs.size)


def _tx60(cell: str) -> list[dict[str, Any]]:
    """The TX60 classifier trained as the study trains it (3 seeds grouped, and 1), and one ordinary model."""
    from training import gru_classifier as gc

    n, batch = 4096, 32
    sets = {k: (torch.randn(m, 10, 9), torch.randint(0, 49, (m,))) for k, m in (("train", n), ("valid", 32))}
    n_train = _n_train("data/staubli_tx60", 10, True)
    out = [_tx60_ordinary(cell, sets, batch) | {"n_train": n_train}]
    for seeds in ((0,), (0, 1, 2)):
        cfg = gc.Config(model=cell, max_epochs=1, patience=1, seeds=seeds)
        groups = len(seeds)
        model = gc.GroupedRecurrentClassifier(9, 49, cell, groups=groups)
        x, y = sets["train"][0][:groups * batch].view(groups, batch, 10, 9), sets["train"][1][:groups * batch]
        out.append({"train": lambda cfg=cfg: gc.train_model(cfg, sets, 49, progress=False, verbose=False), "n": n,
                    "batch": batch, "groups": groups, "model": model,
                    "step": lambda m=model, x=x, y=y: nn.functional.cross_entropy(
                        m(x).flatten(0, 1), y, reduction="sum").div(batch).backward(),
                    "n_train": n_train})
    return out


def _tx60_ordinary(cell: str, sets: dict[str, tuple[torch.Tensor, torch.Tensor]], batch: int) -> dict[str, Any]:
    """One ordinary RecurrentClassifier (``nn.GRU`` / ``nn.LSTM`` layers) trained one epoch by a plain loop."""
    from training import gru_classifier as gc
    from training import pieces

    x_train, y_train = sets["train"]

    def train() -> None:
        torch.manual_seed(0)
        model = gc.RecurrentClassifier(9, 49, cell)
        optimiser = torch.optim.Adam(model.parameters(), lr=1e-3)
        for idx in pieces.batches(x_train.shape[0], batch, torch.Generator().manual_seed(0), x_train.device):
            loss = nn.functional.cross_entropy(model(x_train[idx]), y_train[idx])
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()

    model = gc.RecurrentClassifier(9, 49, cell)
    x, y = x_train[:batch], y_train[:batch]
    return {"train": train, "n": x_train.shape[0], "batch": batch, "groups": "nn", "model": model,
            "step": lambda: nn.functional.cross_entropy(model(x), y).backward()}


def _twin() -> dict[str, Any]:
    from generators.armpi_fpv.config import PAPER
    from generators.armpi_fpv.generator import Generator
    from training.lstm_twin import data
    from training.lstm_twin.config import Config
    from training.lstm_twin.models import make_model
    from training.lstm_twin.train import train_twin

    cfg, rng = Config(max_epochs=1, patience=1), np.random.default_rng(0)
    runs = [data.RunSeries(i, "train", rng.normal(size=(1063, 18)).astype(np.float32), np.zeros(1063, bool), [], {})
            for i in range(1)]
    scaler = data.Standardiser.fit(runs)
    train = data.WindowSet(runs, scaler, 17, cfg)
    valid = data.WindowSet(runs, scaler, 17, cfg, limit=64, rng=rng)
    generator = Generator(PAPER)
    records = {c.name: dataclasses.asdict(c) for c in generator.channels}
    inputs = [records[n] for n in generator.default_inputs]  # the 18 bus readings (column 17: temperature_6)
    model = make_model(cfg, inputs)
    x, y = train.batch(torch.arange(cfg.batch_size))
    return {"train": lambda: train_twin(cfg, train, valid, inputs, "bench", progress=False), "n": len(train),
            "model": model,
            "batch": cfg.batch_size, "step": lambda: nn.functional.mse_loss(model(x), y).backward(),
            "n_train": _n_train("data/armpi_fpv", cfg.span, True)}


def _point_machine(name: str) -> list[dict[str, Any]]:
    """A point-machine classifier as the study trains it (3 seeds grouped, and 1) and one ordinary model (``nn``)."""
    from training.point_machine import train as deep
    from training.point_machine.models import build_model, group_models

    rng, n, batch = np.random.default_rng(0), 512, 64
    x, y = rng.random((n, 1, 4000), dtype=np.float32), rng.integers(0, 5, n)
    n_train = _n_train("data/point_machine", 1, False)
    model = build_model(name, "classification", 1, 4000, 5)
    xb, yb = torch.from_numpy(x[:batch]), torch.from_numpy(y[:batch])
    out = [{"train": lambda: deep.train(name, "classification", (x, y), (x[:64], y[:64]), n_outputs=5, seed=0,
                                        max_epochs=1, patience=1, progress=False),
            "n": n, "batch": batch, "groups": "nn", "model": model,
            "step": lambda: nn.functional.cross_entropy(model(xb), yb).backward(), "n_train": n_train}]
    for seeds in ((0,), (0, 1, 2)):
        groups = len(seeds)
        group = group_models([build_model(name, "classification", 1, 4000, 5) for _ in seeds],
                             [torch.Generator() for _ in seeds])
        xg = torch.from_numpy(x[:groups * batch]).view(groups, batch, 1, 4000)
        yg = torch.from_numpy(y[:groups * batch])
        out.append({"train": lambda seeds=seeds: deep.train_group(name, "classification", (x, y), (x[:64], y[:64]),
                                                                  n_outputs=5, seeds=seeds, max_epochs=1,
                                                                  patience=1, progress=False),
                    "n": n, "batch": batch, "groups": groups, "model": group,
                    "step": lambda m=group, xg=xg, yg=yg: nn.functional.cross_entropy(
                        m(xg).flatten(0, 1), yg, reduction="sum").div(batch).backward(),
                    "n_train": n_train})
    return out


#: Study model -> its setup: a dict, or a list of dicts (variants, e.g. grouped and not) measured side by side.
SETUPS: dict[str, Callable[[], dict[str, Any] | list[dict[str, Any]]]] = {
    "gru_classifier_gru": lambda: _tx60("gru"), "gru_classifier_lstm": lambda: _tx60("lstm"), "lstm_twin": _twin,
    "point_machine_cnn": lambda: _point_machine("cnn"), "point_machine_lstm": lambda: _point_machine("lstm"),
    "point_machine_cnn_lstm": lambda: _point_machine("cnn_lstm"),
}


def bench_study(study: str, threads: int) -> list[dict[str, Any]]:
    """Measured training throughput, FLOP bound and their ratio of one study model (each variant) at ``threads``."""
    torch.set_num_threads(threads)
    setups = SETUPS[study]()
    rows = []
    for setup in setups if isinstance(setups, list) else [setups]:
        groups = setup.get("groups", 1)
        members = 1 if groups == "nn" else groups
        setup["train"]()  # warm-up (allocator, kernels)
        started = time.perf_counter()
        setup["train"]()
        measured = members * setup["n"] / (time.perf_counter() - started)
        bound = step_bound(setup["step"], setup["model"])
        bound_rate = members * setup["batch"] / bound["gemm_seconds_per_step"]
        n_train = setup["n_train"]
        rows.append({"study": study, "groups": groups, "threads": threads, "batch": setup["batch"],
                     "samples_per_s": measured, "flop_per_sample": bound["flop_per_step"] / (members * setup["batch"]),
                     **bound, "bound_samples_per_s": bound_rate, "ratio": bound_rate / measured, "n_train": n_train,
                     "s_per_epoch": members * n_train / measured if n_train else None,
                     "load_average_1min": os.getloadavg()[0]})
    return rows


def bench(studies: tuple[str, ...] = STUDIES, threads: tuple[int, ...] = (1,)) -> dict[str, Any]:
    """Every study at every thread count, with the CPU's peak GEMM rate and the load average at the start."""
    load = os.getloadavg()[0]
    peak = {t: (torch.set_num_threads(t), peak_gemm_gflops())[1] for t in threads}
    rows = [row for s in studies for t in threads for row in bench_study(s, t)]
    return {"load_average_1min_at_start": load, "peak_gemm_gflops": peak, "rows": rows}


def markdown(result: dict[str, Any]) -> str:
    """The throughput table in Markdown."""
    peak = ", ".join(f"{v:.1f} GFLOP/s at {t} thread(s)" for t, v in result["peak_gemm_gflops"].items())
    lines = [f"Training throughput vs FLOP bound (peak float32 GEMM {peak}; 1-min load average "
             f"{result['load_average_1min_at_start']:.1f} at the start):", "",
             "| study | groups | threads | batch | samples/s | s/epoch (n_train) | MFLOP/sample "
             "| GEMM GFLOP/s at its shapes | FLOP-bound samples/s | bound / measured | load |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in result["rows"]:
        epoch = "–" if r["s_per_epoch"] is None else f"{r['s_per_epoch']:.0f} ({r['n_train']:,})"
        lines.append(f"| {r['study']} | {r['groups']} | {r['threads']} | {r['batch']} | {r['samples_per_s']:,.0f} "
                     f"| {epoch} | "
                     f"{r['flop_per_sample'] / 1e6:.2f} | {r['gemm_gflops_at_shapes']:.1f} | "
                     f"{r['bound_samples_per_s']:,.0f} | {r['ratio']:.2f} | {r['load_average_1min']:.1f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point: print the table, write JSON and Markdown beside ``--out``."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks.training", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--studies", default=",".join(STUDIES))
    parser.add_argument("--threads", default="1", help="comma-separated thread counts")
    parser.add_argument("--out", type=Path, default=Path("results/bench_training.json"))
    args = parser.parse_args(argv)
    studies = tuple(args.studies.split(","))
    unknown = [s for s in studies if s not in SETUPS]
    if unknown:
        print(f"error: unknown studies {unknown} (choose from {', '.join(STUDIES)})", file=sys.stderr)
        return 2
    result = bench(studies, tuple(int(t) for t in args.threads.split(",")))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    args.out.with_suffix(".md").write_text(markdown(result))
    print(markdown(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())

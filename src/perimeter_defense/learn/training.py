"""Imitation of the expert (paper section 4.5): cross-entropy against the expert's candidate slot.

The paper's recipe is the default: Adam with ``betas = (0.5, 0.999)``, learning rate
cosine-annealed from ``5e-3`` to ``1e-6`` over the epochs. Each epoch logs the training loss and
the validation accuracy (agreement with the expert on labelled defenders) to ``metrics.csv``
(and TensorBoard when it is installed), and saves ``last.pt`` (everything needed to resume)
and, when validation accuracy improves, ``best.pt`` (weights and configuration only).

A run killed at any moment resumes from the last finished epoch and ends with the weights and
metrics of an uninterrupted run: epoch ``e`` shuffles with a generator seeded by
``(seed, e)``, and ``last.pt`` holds the optimizer, the schedule and the global torch RNG
state besides the weights. Every file is written atomically, ``best.pt`` before ``last.pt``
before ``metrics.csv``: a kill between two writes leaves ``best.pt`` at most one epoch ahead
(the resumed run rewrites it with the same weights) and ``metrics.csv`` at most one behind
(rewritten on resume).

Checkpoints are plain dictionaries of tensors and numbers, read back with
``torch.load(weights_only=True)``, so loading one never unpickles arbitrary objects.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.io import (
    atomic_write_text,
    check_run_folder,
    remove_stale_temporaries,
    run_folder_lock,
)
from perimeter_defense.learn.checkpoint import CHECKPOINT_FORMAT, load_checkpoint, save_checkpoint
from perimeter_defense.learn.features import (
    FeatureConfig,
    assemble_inputs,
    input_dim,
    shift_from_neighbours,
)
from perimeter_defense.learn.models import MODEL_KINDS, DecisionNetwork, ModelConfig, build_model
from perimeter_defense.learn.shards import (
    MANIFEST,
    check_complete,
    check_folder,
    load_split,
    read_manifest,
)
from perimeter_defense.reading import read_input_bytes
from perimeter_defense.sim.bounds import MAX_SEED
from perimeter_defense.sim.perception import PerceptionConfig

METRIC_FIELDS = (
    "epoch",
    "lr",
    "train_loss",
    "train_accuracy",
    "val_loss",
    "val_accuracy",
    "seconds",
)
#: Files of a run folder, each written atomically.
RUN_FILES = ("config.json", "best.pt", "last.pt", "metrics.csv")
#: The paper's networks ``train`` fits -> their network kind. ``gnn`` and ``mlp`` are the
#: coordination policies of :mod:`~perimeter_defense.learn.coordination` (``dagger``).
PAPER_MODELS = {"gnn-paper": "gnn", "mlp-paper": "mlp"}
#: Most epochs of one run, as ``dagger --epochs`` (a count past it is a typo, not a plan).
MAX_EPOCHS = 10_000
#: What ``last.pt`` holds besides the weights, so a run can resume from it.
RESUME_KEYS = ("optimizer", "scheduler", "epoch", "best_val_accuracy", "metrics")


@dataclass(frozen=True)
class TrainConfig:
    """Training recipe (paper section 4.5)."""

    model: str = "gnn-paper"
    """The paper's network: gnn-paper (graph filters) or mlp-paper (none)."""
    hops: int = 3
    """K of the graph filters."""
    payoff_feature: bool = True
    """Give each candidate's payoff p*/R as a 4th intruder feature."""
    epochs: int = 20
    """Passes over the training split."""
    batch_size: int = 64
    """Game states per gradient step."""
    lr: float = 5e-3
    """Initial learning rate."""
    lr_min: float = 1e-6
    """Final learning rate of the cosine schedule."""
    beta1: float = 0.5
    """Adam's first-moment decay."""
    beta2: float = 0.999
    """Adam's second-moment decay."""
    seed: int = 0
    """Seed of the initial weights and of the batch order."""
    max_train_samples: int | None = None
    """Use at most this many training states (the first ones); None: all."""

    def __post_init__(self) -> None:
        check_model(self.model)
        for name in ("epochs", "batch_size"):
            if getattr(self, name) < 1:
                raise PerimeterDefenseError(
                    f"{name} must be at least 1; got {getattr(self, name)!r}"
                )
        if self.epochs > MAX_EPOCHS:
            raise PerimeterDefenseError(
                f"epochs must be at most {MAX_EPOCHS:,}; got {self.epochs!r}"
            )
        if not 0 <= self.seed <= MAX_SEED:
            raise PerimeterDefenseError(f"seed must lie in [0, 2**63); got {self.seed!r}")
        if self.hops < 0:
            raise PerimeterDefenseError(f"hops must be non-negative; got {self.hops!r}")
        if not 0 < self.lr_min <= self.lr:
            raise PerimeterDefenseError(f"need 0 < lr_min <= lr; got {self.lr_min!r}, {self.lr!r}")

    @property
    def kind(self) -> str:
        """The network kind of :class:`~perimeter_defense.learn.models.ModelConfig`."""
        return PAPER_MODELS[self.model]


def check_model(name: str) -> str:
    """``name`` if it is one of :data:`PAPER_MODELS`; else an error saying what trains it.

    Raises:
        PerimeterDefenseError: ``gnn`` and ``mlp`` are the coordination policies, trained by
            ``perimeter-defense dagger``; any other name is unknown.
    """
    if name in PAPER_MODELS:
        return name
    choose = " or ".join(PAPER_MODELS)
    if name in MODEL_KINDS:
        flag = " --no-messages" if name == "mlp" else ""
        raise PerimeterDefenseError(
            f"model {name!r} is the learned coordination policy, trained by perimeter-defense"
            f" dagger{flag}; train fits the paper's networks: {choose}"
        )
    raise PerimeterDefenseError(f"unknown model {name!r}; choose {choose}")


@dataclass
class Tensors:
    """One split in memory.

    Shapes:
        x ``(S, N, D)``, shift ``(S, N, N)``, mask ``(S, N, F_A)``, label ``(S, N)`` (``-1``:
        left out of the loss).
    """

    x: torch.Tensor
    shift: torch.Tensor
    mask: torch.Tensor
    label: torch.Tensor

    def __len__(self) -> int:
        return int(self.x.shape[0])


def load_tensors(
    folder: str | os.PathLike,
    split: str,
    features: FeatureConfig,
    limit: int | None = None,
    allow_incomplete: bool = False,
) -> list[Tensors]:
    """Learning inputs of one split of a dataset (every shard, all parts), one group per team
    size so that no batch is padded.

    Args:
        limit: keep at most this many states in all (the first ones of each group, in
            proportion to the group's size).
        allow_incomplete: also read parts that ``generate`` has not finished.
    """
    shards = load_split(folder, split, allow_incomplete=allow_incomplete)
    if not shards:
        raise PerimeterDefenseError(f"dataset {str(folder)!r} has no shards")
    groups: dict[int, list[tuple]] = {}
    shards = [s for s in shards if len(s["alive"])]  # a tiny shard may hold no state of a split
    if not shards:
        raise PerimeterDefenseError(
            f"dataset {str(folder)!r} has no {split} states; generate more samples"
            " (each shard keeps 60/20/20 % for train/val/test)"
        )
    for s in shards:
        x = assemble_inputs(
            s["intruders"], s["candidate_mask"], s["neighbours"], s["neighbour_mask"], features
        )
        sh = shift_from_neighbours(s["neighbour_index"].astype(np.int64), s["neighbour_mask"])
        groups.setdefault(s["alive"].shape[1], []).append(
            (x, sh, s["candidate_mask"], s["label"].astype(np.int64))
        )
    out = []
    total = sum(sum(len(g[0]) for g in parts) for parts in groups.values())
    for n in sorted(groups):
        t = Tensors(
            *(torch.from_numpy(np.concatenate([g[i] for g in groups[n]])) for i in range(4))
        )
        if limit is not None and total:
            k = int(round(limit * len(t) / total))
            t = Tensors(t.x[:k], t.shift[:k], t.mask[:k], t.label[:k])
        out.append(t)
    return out


def _batches(
    groups: list[Tensors], batch_size: int, generator: torch.Generator | None
) -> list[Tensors]:
    """Batches of ``batch_size`` states, each of one team size; shuffled given a generator."""
    pieces = []
    for gi, g in enumerate(groups):
        order = (
            torch.randperm(len(g), generator=generator)
            if generator is not None
            else torch.arange(len(g))
        )
        pieces += [(gi, order[i : i + batch_size]) for i in range(0, len(g), batch_size)]
    if generator is not None:
        pieces = [pieces[i] for i in torch.randperm(len(pieces), generator=generator).tolist()]
    return [
        Tensors(
            groups[gi].x[idx], groups[gi].shift[idx], groups[gi].mask[idx], groups[gi].label[idx]
        )
        for gi, idx in pieces
    ]


def _dataset_perception(
    folder: str | os.PathLike, allow_incomplete: bool
) -> tuple[PerceptionConfig, list[int]]:
    manifest = read_manifest(check_folder(folder))
    if not manifest["parts"]:
        raise PerimeterDefenseError(f"dataset {str(folder)!r} is empty; run generate first")
    if not allow_incomplete:
        check_complete(folder, manifest)
    configs = [p["config"] for p in manifest["parts"].values()]
    keys = ("n_intruder_features", "n_defender_features", "communication_range")
    first = configs[0]
    counts = ("n_intruder_features", "n_defender_features", "team_size")
    for c in configs:
        if any(not isinstance(c.get(k), int | float) for k in (*keys, "team_size")):
            raise PerimeterDefenseError(
                f"a part of {str(folder)!r} lacks one of {(*keys, 'team_size')} in its config"
            )
        for k in counts:  # counts are whole numbers (a bool is not a count either)
            if isinstance(c[k], bool) or not isinstance(c[k], int) or c[k] < 0:
                raise PerimeterDefenseError(
                    f"a part of {str(folder)!r} has {k} = {c[k]!r} in its config; expected a"
                    " non-negative integer"
                )
    for c in configs[1:]:
        if any(c[k] != first[k] for k in keys):
            raise PerimeterDefenseError(
                f"parts of {str(folder)!r} disagree on the perception settings {keys}"
            )
    return (
        PerceptionConfig(
            n_intruder_features=first["n_intruder_features"],
            n_defender_features=first["n_defender_features"],
            communication_range=first["communication_range"],
        ),
        sorted({c["team_size"] for c in configs}),
    )


def _perception_dict(p: PerceptionConfig) -> dict:
    return {
        "n_intruder_features": p.n_intruder_features,
        "n_defender_features": p.n_defender_features,
        "communication_range": p.communication_range,
        "field_of_view": p.field_of_view,
        "sensing_range": p.sensing_range,
    }


def _loss_and_hits(model: DecisionNetwork, batch: Tensors) -> tuple[torch.Tensor, int, int]:
    logits = model(batch.x, batch.shift, batch.mask)
    flat_logits = logits.reshape(-1, logits.shape[-1])
    flat_label = batch.label.reshape(-1)
    keep = flat_label >= 0
    if not keep.any():
        return flat_logits.sum() * 0.0, 0, 0
    loss = nn.functional.cross_entropy(flat_logits[keep], flat_label[keep])
    hits = int((flat_logits[keep].argmax(-1) == flat_label[keep]).sum())
    return loss, hits, int(keep.sum())


def evaluate_accuracy(
    model: DecisionNetwork, data: list[Tensors], batch_size: int = 512
) -> tuple[float, float]:
    """``(mean loss, accuracy)`` over the labelled defenders of ``data``."""
    model.eval()
    total_loss, hits, count = 0.0, 0, 0
    with torch.inference_mode():
        for batch in _batches(data, batch_size, None):
            loss, h, c = _loss_and_hits(model, batch)
            total_loss += float(loss) * c
            hits += h
            count += c
    return (total_loss / max(count, 1), hits / max(count, 1))


def _config_for(data: str | os.PathLike, config: TrainConfig, allow_incomplete: bool = False):
    perception, team_sizes = _dataset_perception(data, allow_incomplete)
    features = FeatureConfig(payoff_feature=config.payoff_feature)
    model_config = ModelConfig(
        kind=config.kind,
        input_dim=input_dim(
            perception.n_intruder_features, perception.n_defender_features, features
        ),
        n_candidates=perception.n_intruder_features,
        hops=config.hops,
    )
    return perception, team_sizes, features, model_config


def train(
    data: str | os.PathLike,
    out: str | os.PathLike,
    config: TrainConfig = TrainConfig(),
    resume: bool = False,
    progress: bool = False,
    allow_incomplete: bool = False,
    overwrite: bool = False,
) -> dict:
    """Train a network on a demonstration dataset; returns the final metrics and paths.

    Args:
        data: dataset folder written by :func:`perimeter_defense.learn.datagen.generate`.
        out: run folder (``last.pt``, ``best.pt``, ``metrics.csv``, ``config.json``).
        config: recipe.
        resume: continue from ``out/last.pt`` (same recipe and data required).
        progress: show progress bars.
        allow_incomplete: train on parts that ``generate`` has not finished writing (refused
            by default, as a dataset that is still growing or was cut short).
        overwrite: replace the files of another run (other recipe or data) in ``out``;
            without it such a folder is refused before any work.
    """
    if resume and overwrite:
        raise PerimeterDefenseError(
            "resume (continue the run in the folder) and overwrite (replace it) exclude each other"
        )
    out = Path(out)
    with run_folder_lock(out, ".train.lock"):
        return _train(data, out, config, resume, progress, allow_incomplete, overwrite)


def _train(
    data: str | os.PathLike,
    out: Path,
    config: TrainConfig,
    resume: bool,
    progress: bool,
    allow_incomplete: bool,
    overwrite: bool,
) -> dict:
    out = Path(out)
    perception, team_sizes, features, model_config = _config_for(data, config, allow_incomplete)
    manifest_sha = hashlib.sha256(read_input_bytes(Path(data) / MANIFEST, "manifest")).hexdigest()
    record = {
        "format": CHECKPOINT_FORMAT,
        "model_config": model_config.to_dict(),
        "feature_config": asdict(features),
        "perception": _perception_dict(perception),
        "train_config": asdict(config),
        "team_sizes": team_sizes,
        "data_sha256": manifest_sha,
    }
    if not resume:  # a resume checks last.pt against the recipe and the data itself
        check_run_folder(
            out, RUN_FILES, "config.json", _run_settings, record, "training run", overwrite
        )
    torch.manual_seed(config.seed)
    model = build_model(model_config)
    optimizer = torch.optim.Adam(
        model.parameters(), lr=config.lr, betas=(config.beta1, config.beta2)
    )
    scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(
        optimizer, T_max=config.epochs, eta_min=config.lr_min
    )
    metrics: list[dict] = []
    start_epoch, best = 0, -1.0
    rng_state = None
    if resume:
        last = out / "last.pt"
        if not last.exists():
            raise PerimeterDefenseError(f"cannot resume: {str(last)!r} does not exist")
        _, saved = load_checkpoint(last)
        lacking = [k for k in RESUME_KEYS if k not in saved]
        if lacking:
            raise PerimeterDefenseError(
                f"cannot resume: {str(last)!r} holds weights only, not a training state "
                f"(no {', '.join(lacking)}); was best.pt or an exported file copied over it?"
            )
        if saved.get("train_config") != asdict(config):
            raise PerimeterDefenseError(
                f"cannot resume {str(last)!r}: it was trained with {saved.get('train_config')}"
            )
        if saved.get("data_sha256") != manifest_sha:
            raise PerimeterDefenseError(f"cannot resume {str(last)!r}: the dataset has changed")
        model.load_state_dict(saved["state_dict"])
        optimizer.load_state_dict(saved["optimizer"])
        scheduler.load_state_dict(saved["scheduler"])
        start_epoch, best, metrics = saved["epoch"], saved["best_val_accuracy"], saved["metrics"]
        rng_state = saved.get("rng_state")  # absent from checkpoints of older versions
    train_data = load_tensors(data, "train", features, config.max_train_samples, allow_incomplete)
    val_data = load_tensors(data, "val", features, allow_incomplete=allow_incomplete)
    n_train, n_val = sum(map(len, train_data)), sum(map(len, val_data))
    if n_train == 0:
        raise PerimeterDefenseError(f"dataset {str(data)!r} has an empty training split")
    meta = {**record, "data": str(data), "train_samples": n_train}
    out.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(out, RUN_FILES)
    atomic_write_text(out / "config.json", json.dumps(meta, indent=1, default=str) + "\n")
    if resume:  # a kill between last.pt and metrics.csv left the table one epoch behind
        _write_metrics(out / "metrics.csv", metrics)
    if rng_state is not None:
        torch.set_rng_state(rng_state)
    writer = _tensorboard(out)
    epochs = range(start_epoch, config.epochs)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=config.epochs, initial=start_epoch, unit="epoch", desc="train")
    for epoch in epochs:
        t0 = time.time()
        model.train()
        # reduced to the 64 bits a torch seed holds (the same for every seed below 1.8e14)
        generator = torch.Generator().manual_seed((config.seed * 100003 + epoch) % 2**64)
        lr = optimizer.param_groups[0]["lr"]
        total_loss, hits, count = 0.0, 0, 0
        for batch in _batches(train_data, config.batch_size, generator):
            loss, h, c = _loss_and_hits(model, batch)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            total_loss += float(loss.detach()) * c
            hits += h
            count += c
        scheduler.step()
        val_loss, val_acc = evaluate_accuracy(model, val_data)
        row = {
            "epoch": epoch + 1,
            "lr": lr,
            "train_loss": total_loss / max(count, 1),
            "train_accuracy": hits / max(count, 1),
            "val_loss": val_loss,
            "val_accuracy": val_acc,
            "seconds": time.time() - t0,
        }
        metrics.append(row)
        state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        if val_acc > best:
            best = val_acc
            save_checkpoint(
                out / "best.pt",
                {**meta, "state_dict": state, "epoch": epoch + 1, "val_accuracy": val_acc},
            )
        save_checkpoint(
            out / "last.pt",
            {
                **meta,
                "state_dict": state,
                "optimizer": optimizer.state_dict(),
                "scheduler": scheduler.state_dict(),
                "epoch": epoch + 1,
                "best_val_accuracy": best,
                "metrics": metrics,
                "rng_state": torch.get_rng_state(),
            },
        )
        _write_metrics(out / "metrics.csv", metrics)
        if writer is not None:
            for key in ("train_loss", "train_accuracy", "val_loss", "val_accuracy", "lr"):
                writer.add_scalar(key, row[key], epoch + 1)
        if bar is not None:
            bar.set_postfix(loss=f"{row['train_loss']:.3f}", val_acc=f"{val_acc:.3f}")
            bar.update(1)
    if bar is not None:
        bar.close()
    if writer is not None:
        writer.close()
    return {
        "run": str(out),
        "best": str(out / "best.pt"),
        "last": str(out / "last.pt"),
        "best_val_accuracy": best,
        "epochs": len(metrics),
        "train_samples": n_train,
        "val_samples": n_val,
        "metrics": metrics,
    }


def _write_metrics(path: Path, metrics: list[dict]) -> None:
    buffer = io.StringIO()
    w = csv.DictWriter(buffer, fieldnames=METRIC_FIELDS)
    w.writeheader()
    for row in metrics:
        w.writerow({k: row[k] for k in METRIC_FIELDS})
    atomic_write_text(path, buffer.getvalue())


def _run_settings(record: object) -> dict | None:
    """What a training run's ``config.json`` records of its recipe and data (not the data's
    path, which may move, nor the sample count it implies)."""
    if not isinstance(record, dict) or record.get("format") != CHECKPOINT_FORMAT:
        return None
    return {k: v for k, v in record.items() if k not in ("data", "train_samples")}


def _tensorboard(out: Path):
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # tensorboard is optional
        return None
    return SummaryWriter(str(out / "tensorboard"))

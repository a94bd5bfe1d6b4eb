"""Training of a coordination network (:mod:`.coordination`) on recorded, labelled states.

The states come grouped by team size (what :func:`perimeter_defense.learn.dagger.collect`
records); batches hold whole states of one size, about ``defenders_per_batch`` defenders each.
The loss is the cross-entropy of the last message round plus a share of the earlier rounds'.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import torch

from perimeter_defense.learn.coordination import CoordConfig, CoordinationNetwork
from perimeter_defense.learn.coordination_inputs import edges_from_neighbours


def batch_tensors(g: dict[str, np.ndarray], idx: np.ndarray) -> tuple[dict, torch.Tensor]:
    s = len(idx)
    n, f = g["cmask"].shape[1:3]
    src, dst = edges_from_neighbours(g["nbr"][idx].astype(np.int64), g["nmask"][idx])
    t = s * n
    inputs = {
        "cand": torch.from_numpy(g["cand"][idx].reshape(t, f, -1)),
        "cmask": torch.from_numpy(g["cmask"][idx].reshape(t, f)),
        "cpos": torch.from_numpy(g["cpos"][idx].reshape(t, f, 2)),
        "rot": torch.from_numpy(g["rot"][idx].reshape(t, 2)),
        "dxyz": torch.from_numpy(g["dxyz"][idx].reshape(t, 3)),
        "src": torch.from_numpy(src),
        "dst": torch.from_numpy(dst),
    }
    label = g["label"][idx].reshape(t).astype(np.int64)
    label = np.where(g["cmask"][idx].reshape(t, f).any(-1), label, -1)  # nothing to decide
    return inputs, torch.from_numpy(label)


def split(groups: dict, val_fraction: float, seed: int) -> tuple[dict, dict]:
    rng = np.random.default_rng(seed)
    tr, va = {}, {}
    for n, g in groups.items():
        s = len(g["label"])
        perm = rng.permutation(s)
        k = int(round(s * val_fraction))
        va[n] = {key: v[perm[:k]] for key, v in g.items()}
        tr[n] = {key: v[perm[k:]] for key, v in g.items()}
    return tr, va


def chunks(groups: dict, defenders_per_batch: int, rng: np.random.Generator) -> list:
    out = []
    for n, g in groups.items():
        s = len(g["label"])
        per = max(1, defenders_per_batch // n)
        perm = rng.permutation(s)
        out += [(n, perm[i : i + per]) for i in range(0, s, per)]
    order = rng.permutation(len(out))
    return [out[i] for i in order]


def coordination_accuracy(model: CoordinationNetwork, groups: dict) -> dict[int, float]:
    """Agreement with the expert per team size, over the defenders that have a decision."""
    model.eval()
    acc = {}
    with torch.inference_mode():
        for n, g in groups.items():
            hit = tot = 0
            for _, idx in chunks({n: g}, 4096, np.random.default_rng(0)):
                x, y = batch_tensors(g, idx)
                pred = model(**x).argmax(-1)
                ok = y >= 0
                hit += int((pred[ok] == y[ok]).sum())
                tot += int(ok.sum())
            acc[n] = hit / max(tot, 1)
    return acc


def train_model(
    groups: dict,
    config: CoordConfig,
    epochs: int,
    lr: float = 3e-3,
    seed: int = 0,
    init: CoordinationNetwork | None = None,
    defenders_per_batch: int = 1024,
    aux_weight: float = 0.3,
    log: Callable[[str], None] | None = print,
) -> tuple[CoordinationNetwork, dict]:
    """A network trained on ``groups`` (team size -> arrays of :func:`collect`).

    A pure function of its arguments: the initial weights come from a generator seeded by
    ``seed`` (the global torch generator is left as it was), and the batch order too.
    """
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = CoordinationNetwork(config)
    if init is not None:
        model.load_state_dict(init.state_dict())
    tr, va = split(groups, 0.1, seed)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    rng = np.random.default_rng(seed)
    # every epoch has the same number of batches, so the schedule's length is known without
    # drawing every epoch's order first (each is drawn when its epoch starts, same stream)
    per_epoch = sum(-(-len(g["label"]) // max(1, defenders_per_batch // n)) for n, g in tr.items())
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(
        opt, max(per_epoch * epochs, 1), eta_min=lr * 0.02
    )
    hist = []
    for ep in range(epochs):
        model.train()
        t0, losses = time.perf_counter(), []
        for n, idx in chunks(tr, defenders_per_batch, rng):
            x, y = batch_tensors(tr[n], idx)
            if not bool((y >= 0).any()):
                continue
            outs = model(**x, all_rounds=True)
            ce = [torch.nn.functional.cross_entropy(o, y, ignore_index=-1) for o in outs]
            loss = ce[-1] + aux_weight * sum(ce[:-1]) / max(len(ce) - 1, 1)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
            opt.step()
            sched.step()
            losses.append(float(ce[-1].detach()))
        acc = coordination_accuracy(model, va)
        mean_loss = float(np.mean(losses)) if losses else float("nan")
        hist.append({"epoch": ep, "loss": mean_loss, "val_acc": acc})
        if log is None:
            continue
        log(
            f"  epoch {ep} loss {mean_loss:.4f} val_acc "
            + " ".join(f"N{n}:{a:.3f}" for n, a in sorted(acc.items()))
            + f" ({time.perf_counter() - t0:.0f}s)"
        )
    model.eval()
    return model, {"history": hist}

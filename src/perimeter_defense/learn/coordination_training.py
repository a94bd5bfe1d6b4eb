"""Training of a coordination network (:mod:`.coordination`) on recorded, labelled states.

The states come grouped by team size (what :func:`perimeter_defense.learn.dagger.collect`
records); batches hold whole states of one size, about ``defenders_per_batch`` defenders each.
The loss is the cross-entropy of the last message round plus a share of the earlier rounds'.

With ``temperature > 0`` (metres) the targets are soft heading labels: a defender that should
pursue a candidate is taught ``softmax(-gap / temperature)`` over its candidates, ``gap`` the
distance from each candidate's breaching point to the expert target's, so candidates that
lead the same way (a near tie that a hard label would call wrong) share the credit. With an
``aim_weight`` the network also regresses the arc to the target's breaching point. With a
``coverage_weight`` it is also scored as a team (:func:`coverage_loss`): per-defender labels
ask each of the dozens of defenders that see an urgent intruder whether it is the one the
expert sends, which is not a local fact, while the team only needs someone to go. Validation
holds out whole games (``split="games"``) or random states of the same games (``"states"``,
optimistic: neighbouring states of one game are nearly alike).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import torch

from perimeter_defense.learn.coordination import CoordConfig, CoordinationNetwork
from perimeter_defense.learn.coordination_inputs import GAP_NONE, edges_from_neighbours

#: Largest arc the aim head is asked to regress (metres; farther reads as this far).
AIM_CLIP = 50.0
#: Games a team size needs before one is held out for validation (``split="games"``).
MIN_GAMES_TO_HOLD_OUT = 5


def group_tag(key: int | str) -> str:
    """A group's name in logs: ``N40`` (the recipe's rules) or ``N40c`` (calibrated)."""
    return f"N{key}" if isinstance(key, int) else f"N{key[1:]}{key[0]}"


def group_order(key: int | str) -> tuple[int, int]:
    """Sort key of a group: by team size, the recipe's rules first."""
    return (int(key), 0) if isinstance(key, int) else (int(key[1:]), 1)


def by_group(values: dict) -> list:
    """``values.items()`` in :func:`group_order`."""
    return sorted(values.items(), key=lambda item: group_order(item[0]))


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
    if "wide" in g:
        inputs["wide"] = torch.from_numpy(g["wide"][idx].reshape(t, -1))
    label = g["label"][idx].reshape(t).astype(np.int64)
    label = np.where(g["cmask"][idx].reshape(t, f).any(-1), label, -1)  # nothing to decide
    return inputs, torch.from_numpy(label)


def soft_targets(
    label: torch.Tensor, gap: torch.Tensor, cmask: torch.Tensor, temperature: float
) -> torch.Tensor:
    """``(T, F + 1)`` target distribution of each defender: one-hot at its label, or, where
    the label is a candidate and ``temperature > 0``, ``softmax(-gap / temperature)`` over
    its candidates (rows with label ``-1`` are zero: ignored)."""
    t, f = cmask.shape
    out = torch.zeros(t, f + 1)
    ok = label >= 0
    out[ok, label[ok]] = 1.0
    if temperature > 0:
        pursue = (label >= 0) & (label < f)
        known = cmask & (gap < GAP_NONE)
        g = torch.where(known, gap, torch.full_like(gap, float("inf")))[pursue]
        finite = known[pursue].any(-1)
        soft = torch.softmax(-g[finite] / temperature, -1)
        rows = torch.nonzero(pursue, as_tuple=True)[0][finite]
        out[rows] = torch.cat([soft, torch.zeros(len(rows), 1)], -1)
    return out


def coverage_loss(
    logits: torch.Tensor,
    label: torch.Tensor,
    cmask: torch.Tensor,
    cpos: torch.Tensor,
    per_state: int,
    temperature: float,
) -> torch.Tensor:
    """The team's coverage loss of a batch of whole states (``per_state`` defenders each).

    Every defender acts by a sample of ``softmax(logits / temperature)`` (``gnn-sampled``'s
    decoding), independently; an intruder is taken with chance ``1 - prod_d (1 - q_d(j))``
    over the defenders holding it as a candidate. The loss is the mean of minus the log of
    that chance over the intruders that the labels give some defender (a labelled slot), so
    it does not matter who takes an intruder, only that someone does, and a defender spent
    on an intruder others take is a chance lost elsewhere. An intruder is known by its
    ground position (``cpos``) within its state: two intruders never share one.

    Shapes: logits ``(T, F + 1)`` (the last: hold), label ``(T,)`` (``-1`` ignored),
    cmask ``(T, F)``, cpos ``(T, F, 2)``.
    """
    t, f = cmask.shape
    q = torch.softmax(logits / temperature, -1)[:, :f]
    rows, slots = torch.nonzero(cmask, as_tuple=True)
    if rows.numel() == 0:
        return logits.sum() * 0.0
    # exact keys: the state and the bits of the float32 position
    xy = cpos[rows, slots].float().contiguous().view(torch.int32).to(torch.int64)
    keys = torch.stack([rows // per_state, xy[:, 0], xy[:, 1]], 1)
    _, who = torch.unique(keys, dim=0, return_inverse=True)
    miss = torch.log1p(-q[rows, slots].clamp(max=1 - 1e-6))
    log_missed = torch.zeros(int(who.max()) + 1).index_add(0, who, miss)
    slot_of = torch.full((t, f), -1, dtype=torch.int64)
    slot_of[rows, slots] = who
    pursue = (label >= 0) & (label < f)
    wanted = slot_of[pursue, label[pursue]]
    wanted = torch.unique(wanted[wanted >= 0])
    if wanted.numel() == 0:
        return logits.sum() * 0.0
    taken = -torch.expm1(log_missed[wanted])
    return -torch.log(taken.clamp_min(1e-6)).mean()


def split(groups: dict, val_fraction: float, seed: int, by: str = "states") -> tuple[dict, dict]:
    """Training and validation states of each team size: random states (``by="states"``),
    or whole games (``"games"``, the ``game`` of each state; a size with fewer than
    ``MIN_GAMES_TO_HOLD_OUT`` games has no validation states)."""
    rng = np.random.default_rng(seed)
    tr, va = {}, {}
    for n, g in groups.items():
        s = len(g["label"])
        if by == "games" and "game" in g:
            games = np.unique(g["game"])
            if len(games) < MIN_GAMES_TO_HOLD_OUT:
                tr[n] = g  # too few games to spare one: no validation at this size yet
                continue
            held = rng.permutation(games)[: max(1, int(round(len(games) * val_fraction)))]
            hold = np.isin(g["game"], held)
            va[n] = {key: v[hold] for key, v in g.items()}
            tr[n] = {key: v[~hold] for key, v in g.items()}
            continue
        perm = rng.permutation(s)
        k = int(round(s * val_fraction))
        va[n] = {key: v[perm[:k]] for key, v in g.items()}
        tr[n] = {key: v[perm[k:]] for key, v in g.items()}
    return tr, va


def chunks(groups: dict, defenders_per_batch: int, rng: np.random.Generator) -> list:
    out = []
    for n, g in groups.items():
        s = len(g["label"])
        per = max(1, defenders_per_batch // g["label"].shape[1])
        perm = rng.permutation(s)
        out += [(n, perm[i : i + per]) for i in range(0, s, per)]
    order = rng.permutation(len(out))
    return [out[i] for i in order]


def coordination_accuracy(model: CoordinationNetwork, groups: dict) -> dict[int, float]:
    """Agreement with the expert per team size, over the defenders that have a decision."""
    return validation_scores(model, groups)[0]


def validation_scores(
    model: CoordinationNetwork, groups: dict
) -> tuple[dict[int, float], dict[int, float]]:
    """Per team size: agreement with the expert's label, and the heading error: the mean
    distance (metres) from the chosen candidate's breaching point to the expert target's,
    beyond that of the nearest candidate's (0 for a perfect choice), over the defenders told
    to pursue that chose to (NaN where the states carry no gaps)."""
    model.eval()
    acc, err = {}, {}
    with torch.inference_mode():
        for n, g in groups.items():
            hit = tot = 0
            miss, count = 0.0, 0
            for _, idx in chunks({n: g}, 4096, np.random.default_rng(0)):
                x, y = batch_tensors(g, idx)
                pred = model(**x).argmax(-1)
                ok = y >= 0
                hit += int((pred[ok] == y[ok]).sum())
                tot += int(ok.sum())
                if "gap" in g:
                    f = x["cmask"].shape[1]
                    gap = torch.from_numpy(g["gap"][idx].reshape(-1, f).astype(np.float32))
                    pursue = ok & (y < f) & (pred < f)
                    # beyond the nearest candidate's gap: the part a choice can avoid
                    known = torch.where(x["cmask"] & (gap < GAP_NONE), gap, GAP_NONE)
                    chosen = gap[pursue, pred[pursue]]
                    excess = chosen - known[pursue].min(-1).values
                    excess = excess[chosen < GAP_NONE]
                    miss += float(excess.sum())
                    count += int(excess.numel())
            acc[n] = hit / max(tot, 1)
            err[n] = miss / count if count else float("nan")
    return acc, err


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
    temperature: float = 0.0,
    aim_weight: float = 0.0,
    split_by: str = "states",
    coverage_weight: float = 0.0,
    coverage_temperature: float = 0.25,
) -> tuple[CoordinationNetwork, dict]:
    """A network trained on ``groups`` (team size -> arrays of :func:`collect`).

    A pure function of its arguments: the initial weights come from a generator seeded by
    ``seed`` (the global torch generator is left as it was), and the batch order too.
    ``temperature`` (metres), ``aim_weight``, ``coverage_weight`` (at
    ``coverage_temperature``) and ``split_by``: see the module's docstring.
    """
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = CoordinationNetwork(config)
    if init is not None:
        model.load_state_dict(init.state_dict())
    tr, va = split(groups, 0.1, seed, split_by)
    soft = temperature > 0 or aim_weight > 0
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    rng = np.random.default_rng(seed)
    # every epoch has the same number of batches, so the schedule's length is known without
    # drawing every epoch's order first (each is drawn when its epoch starts, same stream)
    per_epoch = sum(
        -(-len(g["label"]) // max(1, defenders_per_batch // g["label"].shape[1]))
        for g in tr.values()
    )
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(
        opt, max(per_epoch * epochs, 1), eta_min=lr * 0.02
    )
    hist = []
    for ep in range(epochs):
        model.train()
        t0, losses, covers = time.perf_counter(), [], []
        for n, idx in chunks(tr, defenders_per_batch, rng):
            x, y = batch_tensors(tr[n], idx)
            if not bool((y >= 0).any()):
                continue
            if soft:
                if aim_weight > 0:
                    outs, aim = model(**x, all_rounds=True, with_aim=True)
                else:
                    outs = model(**x, all_rounds=True)
                f = x["cmask"].shape[1]
                gap = torch.from_numpy(tr[n]["gap"][idx].reshape(-1, f).astype(np.float32))
                q = soft_targets(y, gap, x["cmask"], temperature)
                rows = y >= 0
                ce = [
                    -(q[rows] * torch.log_softmax(o[rows], -1).clamp_min(-1e4)).sum(-1).mean()
                    for o in outs
                ]
                loss = ce[-1] + aux_weight * sum(ce[:-1]) / max(len(ce) - 1, 1)
                if aim_weight > 0:
                    arc = torch.from_numpy(tr[n]["arc"][idx].reshape(-1))
                    has = torch.isfinite(arc)
                    if bool(has.any()):
                        want = arc[has].clamp(-AIM_CLIP, AIM_CLIP)
                        loss = loss + aim_weight * torch.nn.functional.smooth_l1_loss(
                            aim[has], want
                        )
            else:
                outs = model(**x, all_rounds=True)
                ce = [torch.nn.functional.cross_entropy(o, y, ignore_index=-1) for o in outs]
                loss = ce[-1] + aux_weight * sum(ce[:-1]) / max(len(ce) - 1, 1)
            if coverage_weight > 0:
                cover = coverage_loss(
                    outs[-1],
                    y,
                    x["cmask"],
                    x["cpos"],
                    tr[n]["label"].shape[1],
                    coverage_temperature,
                )
                loss = loss + coverage_weight * cover
                covers.append(float(cover.detach()))
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
            opt.step()
            sched.step()
            losses.append(float(ce[-1].detach()))
        acc, err = validation_scores(model, va)
        mean_loss = float(np.mean(losses)) if losses else float("nan")
        row = {"epoch": ep, "loss": mean_loss, "val_acc": acc}
        if covers:
            row["coverage_loss"] = float(np.mean(covers))
        if soft:  # JSON has no NaN: a size without a pursuing defender reads null
            row["val_heading_m"] = {n: (e if np.isfinite(e) else None) for n, e in err.items()}
        hist.append(row)
        if log is None:
            continue
        log(
            f"  epoch {ep} loss {mean_loss:.4f}"
            + (f" coverage {row['coverage_loss']:.4f}" if covers else "")
            + " val_acc "
            + " ".join(f"{group_tag(n)}:{a:.3f}" for n, a in by_group(acc))
            + (
                " heading_m " + " ".join(f"{group_tag(n)}:{e:.2f}" for n, e in by_group(err))
                if soft
                else ""
            )
            + f" ({time.perf_counter() - t0:.0f}s)"
        )
    model.eval()
    return model, {"history": hist}

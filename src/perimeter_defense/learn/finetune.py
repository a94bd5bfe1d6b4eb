"""A policy-gradient fine-tune of a coordination network on the team's captures.

Imitation teaches each defender the expert's choice; the game rewards the team's captures.
Starting from an imitation checkpoint, the network plays its own games, acting by a sample of
its softmax at ``temperature`` (the decoding of ``gnn-sampled``,
:mod:`~perimeter_defense.policies.sampling`), and is moved toward the choices of the games
that caught more:

- each iteration draws ``scenarios`` scenarios per team size and plays each ``rollouts``
  times in one batch, every copy with its own noise (the game index enters the hash);
- a game's advantage is its captures minus the mean of the same scenario's games, over the
  standard deviation of all advantages (group-relative: the scenario's difficulty cancels);
- every fresh decision of every defender that had a candidate gets its game's advantage,
  the loss ``-A log pi(a | s)`` (REINFORCE; the team's reward, no per-defender credit) plus
  ``kl_weight`` times ``KL(pi || pi_imitation)`` on the same states, to stay near imitation.

Decisions taken from stored logits between two decisions (after a capture) are played but
not learned from. Everything is seeded; a run folder resumes after the last finished
iteration (its network, optimiser and log are written atomically after each one).
"""

from __future__ import annotations

import copy
import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.io import atomic_path, atomic_write_text, run_folder_lock
from perimeter_defense.learn.coordination import CoordinationNetwork, load_coord, save_coord
from perimeter_defense.learn.coordination_inputs import CoordInputs
from perimeter_defense.learn.coordination_policy import CoordinationPolicy
from perimeter_defense.learn.finetune_config import FinetuneConfig
from perimeter_defense.reading import read_json
from perimeter_defense.sim.game import Game, GameConfig
from perimeter_defense.sim.loop import run
from perimeter_defense.sim.scenarios import Scenario, sample_scenario

CONFIG_FILE = "config.json"
LOG_FILE = "log.json"
MODEL_FILE = "model.pt"
STATE_FILE = "state.pt"
LOCK_FILE = ".finetune.lock"
RUN_FORMAT = "perimeter-defense-finetune/1"


@dataclass
class _Decision:
    inputs: CoordInputs
    slot: np.ndarray
    """``(T,)`` chosen candidate slot of each defender (-1: none to learn from)."""
    game: np.ndarray
    """``(T,)`` game index of each defender row."""


class _RecordingPolicy(CoordinationPolicy):
    """``gnn-sampled`` keeping the inputs and the choice of every fresh decision."""

    name = "gnn-sampled"

    def __init__(self, model: CoordinationNetwork, temperature: float) -> None:
        super().__init__(threads=None, temperature=temperature, network=model)
        self.decisions: list[_Decision] = []
        self._fresh: CoordInputs | None = None

    def logits(self, game):
        out, obs, inputs = super().logits(game)
        self._fresh = inputs
        return out, obs, inputs

    def act(self, game: Game) -> np.ndarray:
        self._fresh = None
        targets = super().act(game)
        if self._fresh is not None:  # a fresh decision, not the stored logits' re-pick
            assert self._last is not None
            candidates = self._last[1]
            b, n, f = candidates.shape
            hit = (candidates == targets[..., None]) & (targets[..., None] >= 0)
            slot = np.where(hit.any(-1), hit.argmax(-1), -1).reshape(b * n)
            slot[~self._fresh.cmask.any(-1)] = -1
            game_of = np.repeat(np.arange(b), n)
            self.decisions.append(_Decision(self._fresh, slot, game_of))
        return targets


def _repeated(scenario: Scenario, times: int) -> Scenario:
    return Scenario(
        scenario.radius,
        np.repeat(scenario.defenders, times, 0),
        np.repeat(scenario.intruders, times, 0),
        dict(scenario.overrides),
    )


def play_group(
    model: CoordinationNetwork, n: int, config: FinetuneConfig, seed: int
) -> tuple[np.ndarray, list[_Decision]]:
    """Captures of each game ``(scenarios x rollouts,)`` and the decisions taken in them:
    ``config.scenarios`` scenarios of seed ``seed``, each played ``config.rollouts`` times."""
    base = sample_scenario(n, seed=seed, games=config.scenarios)
    game = Game(_repeated(base, config.rollouts), GameConfig(replan_every=config.replan_every))
    policy = _RecordingPolicy(model, config.temperature)
    policy.reset(game, np.random.default_rng(seed))
    with torch.no_grad():
        run(game, policy, config.replan_every)
    return game.result().captures.astype(np.float64), policy.decisions


def advantages(captures: np.ndarray, rollouts: int) -> np.ndarray:
    """Group-relative advantages: captures minus their scenario's mean (``rollouts``
    consecutive games share a scenario), over the standard deviation of all of them."""
    groups = captures.reshape(-1, rollouts)
    centred = (groups - groups.mean(1, keepdims=True)).reshape(-1)
    spread = centred.std()
    return centred / spread if spread > 0 else centred


def _masked_log_softmax(logits: torch.Tensor, cmask: torch.Tensor, temperature: float):
    f = cmask.shape[1]
    cand = logits[:, :f].masked_fill(~cmask, -torch.inf) / temperature
    return torch.log_softmax(cand, -1)


def update(
    model: CoordinationNetwork,
    reference: CoordinationNetwork,
    optimiser: torch.optim.Optimizer,
    batches: list[tuple[np.ndarray, list[_Decision]]],
    config: FinetuneConfig,
) -> dict[str, float]:
    """One gradient step on the decisions of ``batches`` (each: advantages, decisions)."""
    model.train()
    optimiser.zero_grad()
    rows = sum(int((d.slot >= 0).sum()) for _, ds in batches for d in ds)
    pg_total = kl_total = 0.0
    for adv, decisions in batches:
        for d in decisions:
            keep = d.slot >= 0
            if not keep.any():
                continue
            tensors = d.inputs.torch()
            cmask = tensors["cmask"]
            logp = _masked_log_softmax(model(**tensors), cmask, config.temperature)
            with torch.no_grad():
                ref = _masked_log_softmax(reference(**tensors), cmask, config.temperature)
            index = torch.from_numpy(np.nonzero(keep)[0])
            chosen = logp[index, torch.from_numpy(d.slot[keep])]
            a = torch.from_numpy(adv[d.game[keep]]).to(chosen.dtype)
            pg = -(a * chosen).sum()
            p = logp[index].exp()
            kl = (p * (logp[index] - ref[index]).nan_to_num(0.0, 0.0, 0.0)).sum()
            loss = (pg + config.kl_weight * kl) / max(rows, 1)
            loss.backward()
            pg_total += float(pg.detach()) / max(rows, 1)
            kl_total += float(kl.detach()) / max(rows, 1)
    optimiser.step()
    model.eval()
    return {"policy_loss": pg_total, "kl": kl_total, "decisions": float(rows)}


def finetune(
    config: FinetuneConfig,
    out: str | Path,
    log: Callable[[str], None] | None = print,
) -> list[dict[str, Any]]:
    """Run (or resume) the fine-tune of ``config`` into the folder ``out``; returns the log,
    one entry per iteration: its games' mean fraction caught per team size, before its update."""
    out = Path(out)
    with run_folder_lock(out, LOCK_FILE):  # a refused run in a new folder leaves none
        return _finetune(config, out, log or (lambda line: None))


def _finetune(config: FinetuneConfig, out: Path, log: Callable[[str], None]) -> list[dict]:
    record = {"format": RUN_FORMAT, "config": config.to_json()}
    config_path = out / CONFIG_FILE
    if config_path.exists():
        if read_json(config_path, "fine-tune record") != record:
            raise PerimeterDefenseError(
                f"{str(out)!r} holds a fine-tune of other settings; use another --out"
            )
    reference, meta = load_coord(config.checkpoint)
    if config.fresh:
        torch.manual_seed(config.seed)
        model = CoordinationNetwork(reference.config).eval()
    else:
        model = copy.deepcopy(reference)
    for p in reference.parameters():
        p.requires_grad_(False)
    optimiser = torch.optim.Adam(model.parameters(), lr=config.lr)
    history: list[dict[str, Any]] = []
    if (out / STATE_FILE).exists() and (out / LOG_FILE).exists():
        state = torch.load(out / STATE_FILE, weights_only=True)
        model.load_state_dict(state["model"])
        optimiser.load_state_dict(state["optimiser"])
        history = read_json(out / LOG_FILE, "fine-tune log")["iterations"]
        log(f"resuming after iteration {len(history)}")
    else:
        atomic_write_text(config_path, json.dumps(record, indent=1) + "\n")
    torch.manual_seed(config.seed)
    for it in range(len(history), config.iterations):
        start = time.process_time()
        batches, caught = [], {}
        for k, n in enumerate(config.sizes):
            seed = config.seed + 1_000_003 * it + 7919 * k
            captures, decisions = play_group(model, n, config, seed)
            batches.append((advantages(captures, config.rollouts), decisions))
            caught[str(n)] = float(captures.mean() / n)
        stats = update(model, reference, optimiser, batches, config)
        entry = {"iteration": it, "caught": caught, **stats, "cpu_s": time.process_time() - start}
        history.append(entry)
        _save(model, optimiser, history, out, meta, config)
        shown = " ".join(f"N{n}:{v:.3f}" for n, v in caught.items())
        log(f"iteration {it}: caught {shown}  kl {stats['kl']:.4f}  ({entry['cpu_s']:.0f} s)")
    return history


def _save(model, optimiser, history, out: Path, meta: dict, config: FinetuneConfig) -> None:
    with atomic_path(out / MODEL_FILE) as tmp:
        save_coord(model, tmp, **meta, finetune=config.to_json(), iterations=len(history))
    with atomic_path(out / STATE_FILE) as tmp:
        torch.save({"model": model.state_dict(), "optimiser": optimiser.state_dict()}, tmp)
    atomic_write_text(out / LOG_FILE, json.dumps({"iterations": history}, indent=1) + "\n")

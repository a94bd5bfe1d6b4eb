"""MAPPO from scratch on the batched TorchRL environment; with ``--agents both``, self-play.

Defenders: one shared decentralised actor (``--actor gnn``: the graph actor of
``gnn_actor.py`` on the defender's own observation and its neighbours' messages over the
environment's communication graph; ``--actor mlp``: an MLP on the own observation only),
``MaskedCategorical`` over the action mask, and one shared centralised critic on every
defender's observation (MAPPO). The team reward is ``+1`` per capture and ``-1`` per
intrusion. With ``--agents both`` the intruders learn at the same time (their own MLP actor
over ``intruder_actions`` breaching points and centralised critic, reward minus the
defenders'): defenders against learned intruders.

The defenders are evaluated at intervals on fixed held-out games against the paper's
equilibrium intruders (and, in self-play, against the learned intruders), and at the end
against ``random`` on the same games, game by game::

    python examples/mappo_torchrl.py --minutes 20 --out docs/rl/mappo-scratch
    python examples/mappo_torchrl.py --agents both --minutes 5 --eval-every 40 \
        --out docs/rl/selfplay
    python examples/mappo_torchrl.py --quick --out /tmp/mappo                # seconds
    python examples/mappo_torchrl.py --evaluate docs/rl/mappo-scratch/actor.pt \
        --out docs/rl/mappo-scratch

``--evaluate`` loads a saved actor and writes ``eval.json``: its captures game by game against
``random``'s, with argmax and with drawn actions.

Outputs in ``--out``: ``log.json`` (settings, curve, final table, per-game captures),
``curve.png``, ``actor.pt``. Needs the ``rl`` extra (``pip install -e ".[rl]"``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.collectors import Collector
from torchrl.modules import MaskedCategorical, MultiAgentMLP, ProbabilisticActor
from torchrl.objectives import ClipPPOLoss, ValueEstimators

sys.path.insert(0, str(Path(__file__).resolve().parent))
from gnn_actor import GraphActor  # noqa: E402

from perimeter_defense import GameConfig, make_policy, play, sample_scenario  # noqa: E402
from perimeter_defense.env import batched_env, flat_layout, torchrl_env  # noqa: E402
from perimeter_defense.policies.sampling import candidate_gumbel, pair_gumbel  # noqa: E402


class MLPActor(nn.Module):
    """Logits from the own flat observation (same call signature as ``GraphActor``)."""

    def __init__(self, obs_size: int, n_actions: int, width: int) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(obs_size, width),
            nn.Tanh(),
            nn.Linear(width, width),
            nn.Tanh(),
            nn.Linear(width, n_actions),
        )

    def forward(self, observation, neighbours=None, neighbour_mask=None):
        return self.net(observation)


def build(args: argparse.Namespace, env) -> dict[str, dict]:
    """Actor net, probabilistic actor and critic of every learning group."""
    out = {}
    for group in env.group_map:
        n = len(env.group_map[group])
        obs_size = env.observation_spec[group, "observation"].shape[-1]
        if group == "defender":
            n_actions = env.engine.n_actions
            in_keys = [(group, "observation"), (group, "neighbours"), (group, "neighbour_mask")]
            if args.actor == "gnn":
                layout = flat_layout(
                    env.engine.options.perception_config,
                    True,
                    env.engine.observe_target,
                    env.engine.observe_payoff,
                )
                net: nn.Module = GraphActor(layout, width=args.width, rounds=args.rounds)
            else:
                net = MLPActor(obs_size, n_actions, args.width)
        else:
            n_actions = env.engine.intruder_n_actions
            in_keys = [(group, "observation")]
            net = MLPActor(obs_size, n_actions, args.width)
        actor = ProbabilisticActor(
            TensorDictModule(net, in_keys=in_keys, out_keys=[(group, "logits")]),
            in_keys={"logits": (group, "logits"), "mask": (group, "action_mask")},
            out_keys=[(group, "action")],
            distribution_class=MaskedCategorical,
            return_log_prob=True,
            log_prob_key=(group, "action_log_prob"),
        )
        critic_net = MultiAgentMLP(
            n_agent_inputs=obs_size,
            n_agent_outputs=1,
            n_agents=n,
            centralised=True,
            share_params=True,
            depth=2,
            num_cells=args.width,
            activation_class=nn.Tanh,
        )
        critic = TensorDictModule(
            critic_net, in_keys=[(group, "observation")], out_keys=[(group, "state_value")]
        )
        out[group] = {"net": net, "actor": actor, "critic": critic}
    return out


#: How the evaluation turns the actor's logits into actions.
DECODINGS = ("argmax", "sample", "consistent")
#: Intruder id of the hold action in the fixed noise of ``--decode consistent``.
HOLD_ID = 2**40


def _act(net: nn.Module, obs: dict, decode: str, generator: torch.Generator, noise=None):
    """Actions by the argmax, by a fresh sample each decision (``sample``), or by a sample
    with each defender's Gumbel noise fixed per intruder for the game (``consistent``:
    ``noise`` ``(B, N, N_A^f + 1)``, the decoding of the registry's ``gnn-sampled``)."""
    logits = net(
        torch.from_numpy(obs["observation"]),
        torch.from_numpy(obs.get("neighbours", np.zeros(obs["alive"].shape + (0,), np.int64))),
        torch.from_numpy(obs.get("neighbour_mask", np.zeros(obs["alive"].shape + (0,), bool))),
    )
    logits = logits.masked_fill(~torch.from_numpy(obs["action_mask"]), -torch.inf)
    if decode == "argmax":
        return logits.argmax(-1).numpy()
    if decode == "consistent":
        return (logits + torch.from_numpy(noise).to(logits.dtype)).argmax(-1).numpy()
    probs = torch.softmax(logits, -1).reshape(-1, logits.shape[-1])
    return torch.multinomial(probs, 1, generator=generator).reshape(logits.shape[:-1]).numpy()


def _fixed_noise(env, key: int) -> np.ndarray:
    """Gumbel noise of every defender's slots and hold, a function of (game, defender,
    intruder) only, so a defender that sees the same intruders again draws the same."""
    return candidate_gumbel(key, _action_ids(env))


def _action_ids(engine) -> np.ndarray:
    """``(B, N, N_A^f + 1)``: the intruder index of each defender's action, hold as HOLD_ID."""
    candidates = engine.perception().candidates
    hold = np.full(candidates.shape[:-1] + (1,), HOLD_ID, dtype=np.int64)
    return np.concatenate([candidates, hold], axis=-1)


class ConsistentExplorer(nn.Module):
    """The defenders' actions while collecting, drawn with noise fixed for each episode.

    ``argmax(logits + g)``, ``g`` each defender's Gumbel noise for each intruder (and hold),
    a function of (episode, defender, intruder) only: at each decision the action is a sample
    of the actor's softmax, as PPO assumes (its log-probability is the softmax's), but a
    defender that sees the same intruders again draws the same, so it keeps a pursuit instead
    of switching back and forth. A game's episode key is drawn anew when its decision count
    (``engine.cycles``) falls, a reset. Used only to collect; the loss reads the
    ``ProbabilisticActor``.
    """

    def __init__(self, net: nn.Module, engine, seed: int) -> None:
        super().__init__()
        self.net, self.engine = net, engine
        self.rng = np.random.default_rng(seed)
        self.keys = self.rng.integers(2**62, size=engine.num_envs, dtype=np.int64)
        self.cycles = np.zeros(engine.num_envs, dtype=np.int64)

    def forward(self, observation, neighbours, neighbour_mask, mask):
        fresh = self.engine.cycles < self.cycles
        self.cycles = self.engine.cycles.copy()
        self.keys[fresh] = self.rng.integers(2**62, size=int(fresh.sum()), dtype=np.int64)
        ids = _action_ids(self.engine)
        noise = pair_gumbel(
            0, self.keys[:, None, None], np.arange(ids.shape[1])[None, :, None], np.maximum(ids, 0)
        )
        logits = self.net(observation, neighbours, neighbour_mask)
        logits = logits.masked_fill(~mask.bool(), -torch.inf)
        action = (logits + torch.from_numpy(noise).to(logits.dtype).reshape(logits.shape)).argmax(
            -1
        )
        log_prob = torch.log_softmax(logits, -1).gather(-1, action.unsqueeze(-1)).squeeze(-1)
        return action, log_prob


def evaluate(
    nets: dict[str, nn.Module], args: argparse.Namespace, against_learned: bool = False
) -> np.ndarray:
    """Captures per held-out game of the learned defenders (``(eval_games,)``).

    The intruders play the paper's equilibrium strategy, or the learned intruder actor
    (``against_learned``). Actions are decoded by ``args.decode`` (a fixed seed).
    """
    agents = "both" if against_learned else "defenders"
    env = batched_env(
        args.eval_games,
        n_defenders=args.n,
        replan_every=args.replan_every,
        observation_type="flat",
        agents=agents,
        observe_target=args.observe_target,
        observe_payoff=args.observe_payoff,
    )
    obs = env.reset(seed=args.eval_seed)
    generator = torch.Generator().manual_seed(0)
    intruder = "argmax" if args.decode == "argmax" else "sample"
    with torch.no_grad():
        while not env.done.all():
            noise = _fixed_noise(env, 0) if args.decode == "consistent" else None
            if against_learned:
                actions = {
                    "defender": _act(
                        nets["defender"], obs["defender"], args.decode, generator, noise
                    ),
                    "intruder": _act(nets["intruder"], obs["intruder"], intruder, generator),
                }
            else:
                actions = _act(nets["defender"], obs, args.decode, generator, noise)
            obs, *_ = env.step(actions)
    return env.captures().astype(float)


def random_captures(args: argparse.Namespace) -> np.ndarray:
    """Captures per held-out game of the ``random`` policy (the same games)."""
    scenario = sample_scenario(args.n, seed=args.eval_seed, games=args.eval_games)
    result = play(scenario, make_policy("random"), GameConfig(replan_every=args.replan_every))
    return result.captures.astype(float)


def make_loss(parts: dict, group: str, args: argparse.Namespace) -> ClipPPOLoss:
    loss = ClipPPOLoss(
        actor_network=parts["actor"],
        critic_network=parts["critic"],
        clip_epsilon=0.2,
        entropy_coeff=args.entropy,
        normalize_advantage=True,
    )
    loss.set_keys(
        reward=(group, "reward"),
        action=(group, "action"),
        sample_log_prob=(group, "action_log_prob"),
        value=(group, "state_value"),
        done=(group, "done"),
        terminated=(group, "terminated"),
        advantage=(group, "advantage"),
        value_target=(group, "value_target"),
    )
    loss.make_value_estimator(ValueEstimators.GAE, gamma=args.gamma, lmbda=0.95)
    return loss


def train(args: argparse.Namespace) -> dict:
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    env = torchrl_env(
        num_envs=args.envs,
        n_defenders=args.n,
        replan_every=args.replan_every,
        agents=args.agents,
        observe_target=args.observe_target,
        observe_payoff=args.observe_payoff,
        reward_sharing=args.reward_sharing,
        seed=args.seed,
    )
    parts = build(args, env)
    nets = {g: p["net"] for g, p in parts.items()}
    actors = [p["actor"] for p in parts.values()]
    if args.explore == "consistent":  # the defenders collect with noise fixed per episode
        actors[0] = TensorDictModule(
            ConsistentExplorer(parts["defender"]["net"], env.engine, args.seed),
            in_keys=[
                ("defender", k)
                for k in ("observation", "neighbours", "neighbour_mask", "action_mask")
            ],
            out_keys=[("defender", "action"), ("defender", "action_log_prob")],
        )
    policy = TensorDictSequential(*actors)
    frames_per_batch = args.envs * args.horizon
    collector = Collector(env, policy, frames_per_batch=frames_per_batch, total_frames=-1)
    losses = {g: make_loss(p, g, args) for g, p in parts.items()}
    optimisers = {g: torch.optim.Adam(losses[g].parameters(), lr=args.lr) for g in parts}
    curve: list[dict] = []
    # the budget is this process's CPU time (one thread: one core's time), so other jobs on a
    # shared machine do not eat into it; wall-clock time is logged beside it
    start, wall_start = time.process_time(), time.perf_counter()
    last_eval, frames = -np.inf, 0
    for it, batch in enumerate(collector):
        for group in parts:
            n = len(env.group_map[group])
            for key in ("done", "terminated"):
                flag = batch.get(("next", key))
                batch.set(("next", group, key), flag.unsqueeze(-1).expand(*flag.shape[:-1], n, 1))
        for loss in losses.values():
            with torch.no_grad():
                loss.value_estimator(
                    batch,
                    params=loss.critic_network_params,
                    target_params=loss.target_critic_network_params,
                )
        flat = batch.reshape(-1)
        for _ in range(args.epochs):
            for idx in torch.randperm(flat.shape[0]).split(args.minibatch):
                for group, loss in losses.items():
                    out = loss(flat[idx])
                    value = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
                    optimisers[group].zero_grad()
                    value.backward()
                    nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
                    optimisers[group].step()
        collector.update_policy_weights_()
        frames += frames_per_batch
        elapsed = time.process_time() - start
        done_budget = elapsed >= args.minutes * 60 or (
            args.iterations and it + 1 >= args.iterations
        )
        if elapsed - last_eval >= args.eval_every or done_budget:
            point = {
                "iteration": it,
                "minutes": elapsed / 60,
                "wall_minutes": (time.perf_counter() - wall_start) / 60,
                "env_steps": frames,
                "train_reward_per_step": float(batch["next", "defender", "reward"].mean()),
                "fraction_caught": float(evaluate(nets, args).mean() / args.n),
            }
            if "intruder" in parts:
                point["fraction_caught_vs_learned"] = float(
                    evaluate(nets, args, against_learned=True).mean() / args.n
                )
            curve.append(point)
            print(json.dumps(point), flush=True)
            last_eval = time.process_time() - start
        if done_budget:
            break
    collector.shutdown()
    return {
        "nets": nets,
        "curve": curve,
        "train_seconds": time.process_time() - start,
        "wall_seconds": time.perf_counter() - wall_start,
    }


def paired(learned: np.ndarray, baseline: np.ndarray) -> dict:
    """Per-game comparison of two capture counts on the same games."""
    diff = learned - baseline
    half = 1.96 * diff.std(ddof=1) / np.sqrt(len(diff)) if len(diff) > 1 else float("nan")
    return {
        "ratio": float(learned.sum() / max(baseline.sum(), 1e-9)),
        "mean_difference": float(diff.mean()),
        "difference_std": float(diff.std(ddof=1)) if len(diff) > 1 else float("nan"),
        "difference_95ci": [float(diff.mean() - half), float(diff.mean() + half)],
        "games_better": int((diff > 0).sum()),
        "games_worse": int((diff < 0).sum()),
    }


def plot(log: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curve, n = log["curve"], log["settings"]["n"]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    minutes = [c["minutes"] for c in curve]
    ax.plot(
        minutes,
        [c["fraction_caught"] for c in curve],
        marker="o",
        ms=3,
        label="learned defenders vs equilibrium intruders",
    )
    if curve and "fraction_caught_vs_learned" in curve[0]:
        ax.plot(
            minutes,
            [c["fraction_caught_vs_learned"] for c in curve],
            marker="s",
            ms=3,
            label="learned defenders vs learned intruders",
        )
    ax.axhline(log["random"]["fraction_caught"], ls="--", color="k", label="random")
    ax.axhline(1.15 * log["random"]["fraction_caught"], ls=":", color="grey", label="1.15 x random")
    ax.set_xlabel("training CPU time (min, 1 thread)")
    ax.set_ylabel(f"fraction caught ({log['settings']['eval_games']} held-out games)")
    title = "self-play MAPPO" if log["settings"]["agents"] == "both" else "MAPPO from scratch"
    ax.set_title(f"{title}, {log['settings']['actor']} actor, N = {n}")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def evaluate_saved(args: argparse.Namespace) -> dict:
    """``eval.json``: a saved actor against ``random`` on the held-out games, both ways."""
    torch.set_num_threads(args.threads)
    env = torchrl_env(
        num_envs=1,
        n_defenders=args.n,
        replan_every=args.replan_every,
        agents=args.agents,
        observe_target=args.observe_target,
        observe_payoff=args.observe_payoff,
    )
    nets = {g: p["net"] for g, p in build(args, env).items()}
    for group, state in torch.load(args.evaluate, weights_only=True).items():
        nets[group].load_state_dict(state)
    baseline = random_captures(args)
    out: dict = {
        "settings": {k: str(v) for k, v in vars(args).items()},
        "random": {"fraction_caught": float(baseline.mean() / args.n)},
    }
    for label in DECODINGS:
        args.decode = label
        learned = evaluate(nets, args)
        out[label] = {
            "fraction_caught": float(learned.mean() / args.n),
            "paired": paired(learned, baseline),
            "per_game": learned.tolist(),
        }
    out["per_game_random"] = baseline.tolist()
    (args.out / "eval.json").write_text(json.dumps(out, indent=2))
    print(json.dumps({k: out[k]["fraction_caught"] for k in ("random", *DECODINGS)}))
    return out


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=10, help="defenders (= intruders)")
    parser.add_argument(
        "--agents",
        choices=("defenders", "both"),
        default="defenders",
        help="both: the intruders learn too (self-play)",
    )
    parser.add_argument("--actor", choices=("gnn", "mlp"), default="gnn")
    parser.add_argument("--rounds", type=int, default=2, help="message rounds (gnn actor)")
    parser.add_argument(
        "--observe-target",
        action="store_true",
        help="defenders observe which slot holds their current target",
    )
    parser.add_argument(
        "--observe-payoff",
        action="store_true",
        help="defenders observe each candidate pair's payoff and breaching point",
    )
    parser.add_argument(
        "--explore",
        choices=("sample", "consistent"),
        default="sample",
        help="how the defenders draw actions while collecting: a fresh sample of the actor's"
        " softmax each decision, or one with noise fixed per (episode, defender, intruder)",
    )
    parser.add_argument(
        "--reward-sharing",
        choices=("team", "own"),
        default="team",
        help="each defender's reward: the team's, or its own captures and the team's intrusions",
    )
    parser.add_argument("--envs", type=int, default=64, help="games per batch (B)")
    parser.add_argument("--horizon", type=int, default=32, help="decision steps per batch")
    parser.add_argument("--replan-every", type=int, default=10, help="game steps per decision")
    parser.add_argument("--minutes", type=float, default=20.0, help="training CPU-time budget")
    parser.add_argument("--iterations", type=int, default=0, help="stop after this many (0: time)")
    parser.add_argument("--epochs", type=int, default=4)
    parser.add_argument("--minibatch", type=int, default=512)
    parser.add_argument("--lr", type=float, default=3e-4)
    parser.add_argument("--gamma", type=float, default=0.99)
    parser.add_argument("--entropy", type=float, default=0.01)
    parser.add_argument("--width", type=int, default=64)
    parser.add_argument("--eval-games", type=int, default=64)
    parser.add_argument("--eval-seed", type=int, default=100_000)
    parser.add_argument("--eval-every", type=float, default=60.0, help="CPU seconds between evals")
    parser.add_argument(
        "--decode",
        choices=DECODINGS,
        default="argmax",
        help="evaluation actions: argmax, a fresh sample each decision, or a sample with noise"
        " fixed per (game, defender, intruder) (consistent)",
    )
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="a few seconds, tiny sizes")
    parser.add_argument("--out", type=Path, default=Path("mappo-out"))
    parser.add_argument("--evaluate", type=Path, default=None, help="a saved actor.pt: evaluate")
    args = parser.parse_args(argv)
    if args.quick:
        args.n, args.envs, args.horizon, args.iterations = 3, 4, 8, 2
        args.eval_games, args.eval_every, args.minibatch, args.epochs = 4, 0.0, 16, 1
        args.width = 16
    args.out.mkdir(parents=True, exist_ok=True)
    if args.evaluate is not None:
        return evaluate_saved(args)
    run = train(args)
    learned = evaluate(run["nets"], args)
    baseline = random_captures(args)
    log = {
        "settings": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
        "torch": torch.__version__,
        "train_seconds": run["train_seconds"],
        "train_wall_seconds": run["wall_seconds"],
        "curve": run["curve"],
        "learned": {"fraction_caught": float(learned.mean() / args.n)},
        "random": {"fraction_caught": float(baseline.mean() / args.n)},
        "paired": paired(learned, baseline),
        "per_game": {"learned": learned.tolist(), "random": baseline.tolist()},
    }
    if args.agents == "both":
        log["learned"]["fraction_caught_vs_learned"] = float(
            evaluate(run["nets"], args, against_learned=True).mean() / args.n
        )
    (args.out / "log.json").write_text(json.dumps(log, indent=2))
    torch.save({g: net.state_dict() for g, net in run["nets"].items()}, args.out / "actor.pt")
    plot(log, args.out / "curve.png")
    print(json.dumps({k: log[k] for k in ("train_seconds", "learned", "random", "paired")}))
    return log


if __name__ == "__main__":
    main()

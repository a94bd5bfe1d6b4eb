"""``--negotiate``: the hand-written negotiation as an option of every decentralised policy.

Any policy's choices become first claims in the protocol of
:mod:`~perimeter_defense.policies.negotiation`: each defender announces its pick over the
communication graph, and a defender that loses a shared target to a better-placed neighbour
moves to its next best own candidate it wins (``p* < 0``), lowest payoff first. The option is an
explicit exchange of intentions, which the paper rules out for its own comparison, so it is
reported under its own name (``greedy+negotiate``, ``gnn+negotiate``, ...) and every
decentralised policy may be given it: the fair rows for the learned policies.
"""

from __future__ import annotations

import numpy as np

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.policies.base import Policy
from perimeter_defense.policies.negotiation import resolve_conflicts
from perimeter_defense.sim.game import Game
from perimeter_defense.sim.solver import solve_pairs

#: Suffix of a policy spec that adds the negotiation (``greedy+negotiate``).
NEGOTIATE_SUFFIX = "+negotiate"
#: Priority of a policy's own pick, above every fallback (fallbacks lie in (0, 1)).
FIRST_CHOICE = 2.0


class NegotiatedPolicy(Policy):
    """``base``'s choices settled with the neighbours before pursuing.

    Args:
        base: a decentralised policy.
        rounds: rounds of announcements; default ``2 K``.
        reach: hops an announcement travels per round; default ``K``, the perception's hops.
    """

    def __init__(self, base: Policy, rounds: int | None = None, reach: int | None = None) -> None:
        if base.centralised:
            raise PerimeterDefenseError(
                f"{base.name} is centralised: --negotiate applies to decentralised policies only"
            )
        self.base = base
        self.name = f"{base.name}{NEGOTIATE_SUFFIX}"
        self.rounds = rounds
        self.reach = reach

    def reset(self, game: Game, rng: np.random.Generator) -> None:
        super().reset(game, rng)
        self.base.reset(game, rng)

    def act(self, game: Game) -> np.ndarray:
        first = self.base.act(game)
        b, n = first.shape
        if n == 0 or game.intruders.shape[1] == 0:
            return first
        obs = game.observation()
        hops = game.perception_config.hops
        rounds = 2 * hops if self.rounds is None else self.rounds
        reach = max(1, hops if self.reach is None else self.reach)
        # the policy's pick joins the candidate slots when it is not one of them (a greedy
        # defender may pick an intruder sensed by a neighbour)
        picked = first[..., None]
        present = ((obs.candidates == picked) & (picked >= 0)).any(-1)
        extra = np.where(present | (first < 0), -1, first)
        candidates = np.concatenate([obs.candidates, extra[..., None]], axis=-1)
        payoff = self._slot_payoffs(game, candidates)
        is_first = (candidates == picked) & (picked >= 0)
        alive = np.take_along_axis(game.intruder_alive, np.maximum(candidates, 0).reshape(b, -1), 1)
        allowed = (
            (candidates >= 0) & alive.reshape(candidates.shape) & game.defender_alive[..., None]
        )
        allowed &= is_first | (payoff < 0)
        # fallbacks by payoff: lower p* (a surer win) ranks higher, all below the first pick
        priority = np.where(is_first, FIRST_CHOICE, 1.0 / (1.0 + np.exp(np.clip(payoff, -50, 50))))
        slot = resolve_conflicts(candidates, allowed, priority, obs.links, rounds, reach)
        targets = np.take_along_axis(candidates, np.maximum(slot, 0)[..., None], -1)[..., 0]
        return np.where((slot >= 0) & game.defender_alive, targets, -1).astype(np.int64)

    @staticmethod
    def _slot_payoffs(game: Game, candidates: np.ndarray) -> np.ndarray:
        """``p*`` of each (defender, candidate slot) pair; ``+inf`` on empty slots."""
        out = np.full(candidates.shape, np.inf)
        bi, ni, fi = np.nonzero(candidates >= 0)
        if bi.size:
            _, p = solve_pairs(
                game.defenders[bi, ni],
                game.intruders[bi, candidates[bi, ni, fi]],
                game.radius,
                game.config.speed_ratio,
                validate=False,
            )
            out[bi, ni, fi] = p
        return out

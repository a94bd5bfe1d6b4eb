"""Decentralized multi-agent perimeter defense on a hemisphere, learned with graph neural networks.

The package implements Lee, Zhou, Ribeiro and Kumar, "Graph Neural Networks for Decentralized
Multi-Agent Perimeter Defense" (arXiv 2301.09689): the one-on-one hemisphere game, the batched
N-vs-M game, the centralised expert, decentralised baselines, perception, and GNN policies
learned by imitation.

The public names below are imported on first use (PEP 562), so ``import perimeter_defense`` is
cheap and pulls in numpy, numba and the rest only when a name is needed.
"""

# no imports at module level: this file runs first on every import, Ctrl-C guard included
TYPE_CHECKING = False

__version__ = "0.3.0"

#: Public name -> module that defines it.
_EXPORTS = {
    "PerimeterDefenseError": "perimeter_defense.errors",
    "Policy": "perimeter_defense.policies.base",
    "expert_assignment": "perimeter_defense.policies.expert",
    "POLICIES": "perimeter_defense.policies.registry",
    "make_policy": "perimeter_defense.policies.registry",
    "policy_names": "perimeter_defense.policies.registry",
    "register_policy": "perimeter_defense.policies.registry",
    "play": "perimeter_defense.policies.rollout",
    "Game": "perimeter_defense.sim.game",
    "GameConfig": "perimeter_defense.sim.game",
    "GameResult": "perimeter_defense.sim.game",
    "breaching_azimuths": "perimeter_defense.sim.payoffs",
    "payoff_matrix": "perimeter_defense.sim.payoffs",
    "Observation": "perimeter_defense.sim.perception",
    "PerceptionConfig": "perimeter_defense.sim.perception",
    "observe": "perimeter_defense.sim.perception",
    "Rules": "perimeter_defense.sim.rules",
    "Scenario": "perimeter_defense.sim.scenarios",
    "ScenarioConfig": "perimeter_defense.sim.scenarios",
    "load_scenario": "perimeter_defense.sim.scenarios",
    "sample_scenario": "perimeter_defense.sim.scenarios",
    "save_scenario": "perimeter_defense.sim.scenarios",
    "solve_pairs": "perimeter_defense.sim.solver",
}

__all__ = [
    "Game",
    "GameConfig",
    "GameResult",
    "Observation",
    "POLICIES",
    "PerceptionConfig",
    "PerimeterDefenseError",
    "Policy",
    "Rules",
    "Scenario",
    "ScenarioConfig",
    "breaching_azimuths",
    "expert_assignment",
    "load_scenario",
    "make_policy",
    "observe",
    "payoff_matrix",
    "play",
    "policy_names",
    "register_policy",
    "sample_scenario",
    "save_scenario",
    "solve_pairs",
]


def __getattr__(name: str) -> object:
    import importlib

    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'perimeter_defense' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])


if TYPE_CHECKING:
    from perimeter_defense.errors import PerimeterDefenseError
    from perimeter_defense.policies.base import Policy
    from perimeter_defense.policies.expert import expert_assignment
    from perimeter_defense.policies.registry import (
        POLICIES,
        make_policy,
        policy_names,
        register_policy,
    )
    from perimeter_defense.policies.rollout import play
    from perimeter_defense.sim.game import Game, GameConfig
    from perimeter_defense.sim.outcome import GameResult
    from perimeter_defense.sim.payoffs import breaching_azimuths, payoff_matrix
    from perimeter_defense.sim.perception import Observation, PerceptionConfig, observe
    from perimeter_defense.sim.rules import Rules
    from perimeter_defense.sim.scenarios import (
        Scenario,
        ScenarioConfig,
        load_scenario,
        sample_scenario,
        save_scenario,
    )
    from perimeter_defense.sim.solver import solve_pairs

"""Decentralized multi-agent perimeter defense on a hemisphere, learned with graph neural networks.

The package implements Lee, Zhou, Ribeiro and Kumar, "Graph Neural Networks for Decentralized
Multi-Agent Perimeter Defense": the one-on-one hemisphere game, the batched N-vs-M game, the
centralised expert, decentralised baselines, perception, and GNN policies learned by imitation.
"""

from .errors import PerimeterDefenseError
from .expert import expert_assignment
from .game import Game, GameConfig, GameResult, play
from .geometry import breaching_azimuths, payoff_matrix, solve_pairs
from .perception import Observation, PerceptionConfig, observe
from .policies import POLICIES, Policy, make_policy, policy_names, register_policy
from .scenarios import Scenario, ScenarioConfig, load_scenario, sample_scenario, save_scenario

__version__ = "0.1.0"

__all__ = [
    "POLICIES",
    "Game",
    "GameConfig",
    "GameResult",
    "Observation",
    "PerceptionConfig",
    "PerimeterDefenseError",
    "Policy",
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

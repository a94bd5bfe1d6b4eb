"""One registry of defender policies, looked up by name.

A policy maps the state of a batch of games to one target intruder per defender, ``-1`` for
none. The CLI, the evaluator, the environment and the tests all read the same registry.
Learned policies are registered as entry points (``"module:attribute"``) and imported only
when built, so choosing ``expert`` or a baseline never imports PyTorch.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from functools import partial
from typing import Any

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.policies.base import Policy
from perimeter_defense.policies.baselines import GreedyPolicy, RandomPolicy
from perimeter_defense.policies.expert import (
    ExpertPolicy,
    HeadingExpertPolicy,
    WindowedExpertPolicy,
)
from perimeter_defense.policies.local_matching import ComponentMatchingPolicy, LocalMatchingPolicy
from perimeter_defense.policies.negotiated import NEGOTIATE_SUFFIX, NegotiatedPolicy

PolicyFactory = Callable[..., Policy]

#: What a policy may sense, from least to most. Every decentralised policy hears its
#: communication neighbours besides; ``state`` is the centralised expert's whole game.
PERCEPTIONS = {
    "nearest": "its N_A^f nearest sensed intruders (paper section 3.2)",
    "wide": "every intruder it senses: its N_A^f nearest (or nearest in azimuth) as"
    " candidates, all of them as the wide view around the perimeter (learn/wide_view.py)",
    "k-hop": "the N_A^f nearest sensed intruders of itself and of every defender within K hops"
    " (paper section 5.3.1's expanded perception)",
    "component": "every intruder sensed within its connected component of the communication"
    " graph, and those defenders",
    "state": "the whole game",
}


@dataclass(frozen=True)
class PolicySpec:
    """What callers need to know of a registered policy, so none of them tests its name."""

    factory: PolicyFactory | str
    """Constructor, or an entry point ``"module:attribute"`` imported on first use."""
    information: str = "local"
    """``"state"``: the whole game (centralised); ``"local"``: its own perception and its
    neighbours' messages (decentralised)."""
    checkpoint: str | None = None
    """Kind of checkpoint it plays (``"coordination"`` or ``"paper"``), None for none."""
    replan_every: int = 1
    """Default re-planning interval in steps (a plan is also re-made at every event)."""
    perception: str = "k-hop"
    """What it may sense, one of :data:`PERCEPTIONS` (a checkpoint may use less)."""
    options: tuple[tuple[str, Any], ...] = ()
    """Constructor options this entry fixes (a variant of another entry's class); options
    given to :func:`make_policy` override them."""
    paper_method: str | None = None
    """The paper's name of the method this policy is (a row of its tables: ``expert``,
    ``gnn``, ``mlp``, ``greedy``, ``random``), None for a method of this project's own."""
    stands_in_for: str | None = None
    """The paper's method this project's own policy is shown in place of when the paper's
    is not played (``gnn`` for the paper's GNN), None for none."""

    def __post_init__(self) -> None:
        if self.perception not in PERCEPTIONS:
            raise PerimeterDefenseError(
                f"perception must be one of {', '.join(PERCEPTIONS)}; got {self.perception!r}"
            )
        if (self.information == "state") != (self.perception == "state"):
            raise PerimeterDefenseError(
                "a centralised policy perceives the whole state, and only it does;"
                f" got information {self.information!r} with perception {self.perception!r}"
            )

    @property
    def learned(self) -> bool:
        """Plays a trained network: one that takes a checkpoint."""
        return self.checkpoint is not None

    @property
    def centralised(self) -> bool:
        """Decides from the whole game state (a dense matching: N^2 memory)."""
        return self.information == "state"

    @property
    def negotiable(self) -> bool:
        """Whether ``+negotiate`` applies: every decentralised policy may be given it."""
        return not self.centralised


#: Temperature of ``gnn-sampled`` and ``mlp-sampled``: each defender acts by a sample of the
#: network's softmax at this temperature, its noise fixed for the game (tuned on the
#: project's seeds 30000+ at N = 40 and 1000; the study in the documentation).
SAMPLING_TEMPERATURE = 0.25

#: The learned coordination policies (imported on first use), and their sampled variants.
_GNN = PolicySpec(
    "perimeter_defense.learn.coordination_policy:CoordinationPolicy",
    checkpoint="coordination",
    replan_every=10,
    perception="wide",
    stands_in_for="gnn",
)
_MLP = replace(
    _GNN,
    factory="perimeter_defense.learn.coordination_policy:NoCommunicationPolicy",
    stands_in_for="mlp",
)


def _sampled(spec: PolicySpec) -> PolicySpec:
    """``spec`` acting by a sample of its network's softmax: the same network and what it may
    use, another method than the one it stands in for."""
    return replace(spec, options=(("temperature", SAMPLING_TEMPERATURE),), stands_in_for=None)


#: Policies by name. Re-planning: under equilibrium play a matched pair's payoff stays
#: constant (paper section 3.5), so the expert's matching and greedy's lowest-payoff choice
#: change only at a capture or an intrusion, where the game re-plans anyway (a test checks the
#: captures equal those of re-planning every step); gnn and mlp decide at 10 Hz (the decision
#: rate study in the documentation); random stays at 1, fewer draws would change its stream.
#: local-matching and component-matching, the decentralised references (the expert's matching
#: on each defender's local information), decide at 10 Hz as the expert; so does
#: greedy-matching, a reading of the paper's greedy (the same local problem, solved greedily).
POLICIES: dict[str, PolicySpec | PolicyFactory | str] = {
    "expert": PolicySpec(
        ExpertPolicy, "state", replan_every=10, perception="state", paper_method="expert"
    ),
    "expert-heading": PolicySpec(HeadingExpertPolicy, "state", replan_every=10, perception="state"),
    "expert-window": PolicySpec(WindowedExpertPolicy, "state", replan_every=10, perception="state"),
    "greedy": PolicySpec(GreedyPolicy, replan_every=10, paper_method="greedy"),
    "random": PolicySpec(RandomPolicy, paper_method="random"),
    "greedy-wide": PolicySpec(
        partial(GreedyPolicy, view="wide"), replan_every=10, perception="wide"
    ),
    "random-wide": PolicySpec(partial(RandomPolicy, view="wide"), perception="wide"),
    "greedy-azimuth": PolicySpec(
        partial(GreedyPolicy, view="azimuth"), replan_every=10, perception="wide"
    ),
    "random-azimuth": PolicySpec(partial(RandomPolicy, view="azimuth"), perception="wide"),
    "local-matching": PolicySpec(LocalMatchingPolicy, replan_every=10),
    "greedy-matching": PolicySpec(partial(LocalMatchingPolicy, solver="greedy"), replan_every=10),
    "component-matching": PolicySpec(
        ComponentMatchingPolicy, replan_every=10, perception="component"
    ),
    "gnn": _GNN,
    "gnn-paper": PolicySpec(
        "perimeter_defense.learn.learned:PaperGNNPolicy",
        checkpoint="paper",
        perception="nearest",
        paper_method="gnn",
    ),
    "mlp": _MLP,
    "gnn-sampled": _sampled(_GNN),
    "mlp-sampled": _sampled(_MLP),
    "mlp-paper": PolicySpec(
        "perimeter_defense.learn.learned:PaperMLPPolicy",
        checkpoint="paper",
        perception="nearest",
        paper_method="mlp",
    ),
}


def register_policy(name: str, factory: PolicySpec | PolicyFactory | str, **traits: Any) -> None:
    """Add a policy to the registry under ``name`` (a spec, or a factory or entry point
    with the :class:`PolicySpec` fields as keywords)."""
    POLICIES[name] = factory if isinstance(factory, PolicySpec) else PolicySpec(factory, **traits)


def policy_spec(name: str) -> PolicySpec:
    """The spec of a registered policy or of a spec string such as ``greedy+negotiate``."""
    base = split_spec(name)[0]
    if base not in POLICIES:
        raise PerimeterDefenseError(f"unknown policy {base!r}; choose one of {', '.join(POLICIES)}")
    entry = POLICIES[base]
    return entry if isinstance(entry, PolicySpec) else PolicySpec(entry)


def policy_names() -> list[str]:
    """Every registered policy, learned ones included."""
    return list(POLICIES)


def split_spec(spec: str) -> tuple[str, bool]:
    """``(registered name, negotiate)`` of a policy spec such as ``greedy+negotiate``."""
    if spec.endswith(NEGOTIATE_SUFFIX):
        return spec[: -len(NEGOTIATE_SUFFIX)], True
    return spec, False


def is_known(spec: str) -> bool:
    """Whether ``spec`` names a registered policy, with or without ``+negotiate``."""
    return split_spec(spec)[0] in POLICIES


def policy_factory(name: str) -> PolicyFactory:
    """The constructor registered as ``name``, importing its module if it is an entry point."""
    spec = policy_spec(name)
    factory = spec.factory
    if isinstance(factory, str):
        module, _, attribute = factory.partition(":")
        try:
            factory = getattr(importlib.import_module(module), attribute)
        except ModuleNotFoundError as exc:  # only a missing dependency, never a bug inside it
            if exc.name != "torch":
                raise
            raise PerimeterDefenseError(
                f"policy {name!r} needs PyTorch, which is not installed"
            ) from None
        POLICIES[name] = replace(spec, factory=factory)
    return factory


def paper_method(name: str) -> str | None:
    """The paper's name of the method registered as ``name`` (None for the project's own
    methods, the ``+negotiate`` variants and unknown names)."""
    return policy_spec(name).paper_method if name in POLICIES else None


def stands_in_for(name: str) -> str | None:
    """The paper's method the project's policy ``name`` is shown in place of (None for none)."""
    return policy_spec(name).stands_in_for if name in POLICIES else None


def paper_policy(method: str, played: Iterable[str]) -> str:
    """Which of the ``played`` policies fills the paper's row ``method``: the paper's method
    itself, else the project's own policy shown in its place; when neither was played, the
    name that would (the project's own first: the one ``reproduce`` plays by default)."""
    played = [p for p in played if p in POLICIES]
    for names, field_name in (
        (played, "paper_method"),
        (played, "stands_in_for"),
        (list(POLICIES), "stands_in_for"),
        (list(POLICIES), "paper_method"),
    ):
        for name in names:
            if getattr(policy_spec(name), field_name) == method:
                return name
    raise PerimeterDefenseError(f"no registered policy is the paper's {method!r}")


def make_policy(name: str, negotiate: bool = False, **options: Any) -> Policy:
    """Build the policy registered as ``name``; ``options`` go to its constructor.

    ``negotiate=True`` (or the spec ``NAME+negotiate``) settles the policy's choices with the
    neighbours by the hand-written protocol (:mod:`~perimeter_defense.policies.negotiated`).
    """
    base, suffixed = split_spec(name)
    factory = policy_factory(base)
    try:
        policy = factory(**{**dict(policy_spec(base).options), **options})
    except TypeError as exc:
        reason = str(exc).split("__init__() ")[-1]
        raise PerimeterDefenseError(f"bad options for policy {base!r}: {reason}") from None
    policy.name = base  # the registered name, also for a variant of another entry's class
    if negotiate or suffixed:
        if not policy_spec(base).negotiable:
            raise PerimeterDefenseError(
                f"{base} is centralised: --negotiate applies to decentralised policies only"
            )
        policy = NegotiatedPolicy(policy)
    return policy

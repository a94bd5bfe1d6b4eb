"""The game as a BenchMARL task: ``PerimeterDefenseTask.PERIMETER_DEFENSE``.

Needs the ``benchmarl`` extra (``pip install -e ".[benchmarl]"``: BenchMARL 1.5 with TorchRL
0.11). The task builds :func:`perimeter_defense.env.torchrl_env` (``B`` games in one
environment, so BenchMARL's ``on_policy_n_envs_per_worker`` games are stepped together),
with flat observations; its options and their defaults are the YAML file
``perimeter_defense/env/conf/perimeter_defense.yaml``, one documented key per option, checked
by :class:`TaskConfig`. Groups: ``defender`` and/or ``intruder`` (option ``agents``); each
group's ``observation`` is the model input, ``action_mask`` the mask of its discrete actions,
``state`` the global state for centralised critics. Both action types are supported.

Example::

    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    from perimeter_defense.env.benchmarl import PerimeterDefenseTask

    task = PerimeterDefenseTask.PERIMETER_DEFENSE.get_from_yaml()
    task.config.update(n_defenders=5)
    experiment = Experiment(
        task=task,
        algorithm_config=MappoConfig.get_from_yaml(),
        model_config=MlpConfig.get_from_yaml(),
        critic_model_config=MlpConfig.get_from_yaml(),
        seed=0,
        config=ExperimentConfig.get_from_yaml(),
    )
    experiment.run()

This module is imported on demand only: :mod:`perimeter_defense.env` itself stays free of
PyTorch, and the TorchRL environment is loaded when BenchMARL builds it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import yaml
from benchmarl.environments.common import Task, TaskClass
from benchmarl.experiment.callback import Callback

from perimeter_defense.errors import PerimeterDefenseError

#: The task's YAML config, shipped inside the package.
CONFIG_PATH = Path(__file__).parent / "conf" / "perimeter_defense.yaml"


@dataclass
class TaskConfig:
    """Options of the BenchMARL task (the YAML file documents each one)."""

    n_defenders: int = 10
    n_intruders: int | None = None
    agents: str = "defenders"
    scenario: str = "paper"
    radius: float | None = None
    capture_reward: float = 1.0
    intrusion_penalty: float = 1.0
    replan_every: int = 10
    max_cycles: int | None = None
    dt: float = 0.01
    t_max: float | None = None
    capture_radius: float = 0.02
    defender_speed: float = 1.0
    intruder_speed: float = 1.0
    intruder_strategy: str = "matched"
    n_intruder_features: int = 10
    n_defender_features: int = 3
    communication_range: float = 1.0
    field_of_view: float = math.pi
    intruder_actions: int = 9
    intruder_observed_defenders: int = 5
    render_game: int = 0
    observe_target: bool = False
    observe_payoff: bool = False
    reward_sharing: str = "team"
    max_steps: int | None = None


def load_config(path: str | Path | None = None) -> dict[str, Any]:
    """The task config from ``path`` (default :data:`CONFIG_PATH`); unknown keys raise."""
    text = Path(path or CONFIG_PATH).read_text()
    raw = yaml.safe_load(text) or {}
    raw.pop("defaults", None)
    known = {f.name for f in fields(TaskConfig)}
    unknown = sorted(set(raw) - known)
    if unknown:
        raise PerimeterDefenseError(f"unknown task option(s) {unknown}; allowed: {sorted(known)}")
    return asdict(TaskConfig(**raw))


def _env_options(config: dict[str, Any]) -> dict[str, Any]:
    options = {k: v for k, v in config.items() if k != "max_steps"}
    for key in ("n_intruders", "radius", "max_cycles", "t_max"):
        if options.get(key) is None:
            options.pop(key, None)
    return options


class PerimeterDefenseClass(TaskClass):
    """BenchMARL's ``TaskClass`` of the game (built by :class:`PerimeterDefenseTask`)."""

    def get_env_fun(
        self,
        num_envs: int,
        continuous_actions: bool,
        seed: int | None,
        device: Any,
    ) -> Callable[[], Any]:
        options = _env_options(self.config)
        options["action_type"] = "continuous" if continuous_actions else "discrete"
        from perimeter_defense.env.torchrl_batched import PerimeterDefenseTorchRLEnv

        def make() -> Any:
            return PerimeterDefenseTorchRLEnv(
                num_envs=num_envs,
                device=device,
                seed=seed,
                observation_type="flat",
                render_mode="rgb_array",
                **options,
            )

        return make

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return True

    def has_render(self, env: Any) -> bool:
        return True

    def max_steps(self, env: Any) -> int:
        if self.config.get("max_steps") is not None:
            return int(self.config["max_steps"])
        if self.config.get("max_cycles") is not None:
            return int(self.config["max_cycles"])
        game = env.engine.game if env.engine._game is not None else None
        t_max = game.t_max if game is not None else _default_t_max(self.config)
        return math.ceil(t_max / (self.config["dt"] * self.config["replan_every"])) + 1

    def group_map(self, env: Any) -> dict[str, list[str]]:
        return env.group_map

    # BenchMARL reads the specs of one environment of the batch (``*_unbatched``)
    def observation_spec(self, env: Any) -> Any:
        spec = env.full_observation_spec_unbatched.clone()
        for group in env.group_map:
            for key in list(spec[group].keys()):
                if key != "observation":
                    del spec[group][key]
        del spec["state"]
        return spec

    def action_mask_spec(self, env: Any) -> Any:
        if not env.engine.discrete:
            return None
        spec = env.full_observation_spec_unbatched.clone()
        for group in env.group_map:
            for key in list(spec[group].keys()):
                if key != "action_mask":
                    del spec[group][key]
        del spec["state"]
        return spec

    def state_spec(self, env: Any) -> Any:
        from torchrl.data import Composite

        return Composite({"state": env.full_observation_spec_unbatched["state"].clone()})

    def info_spec(self, env: Any) -> Any:
        return None

    def action_spec(self, env: Any) -> Any:
        return env.full_action_spec_unbatched

    @staticmethod
    def env_name() -> str:
        return "perimeter_defense"

    @staticmethod
    def render_callback(experiment: Any, env: Any, data: Any) -> Any:
        return env.render(mode="rgb_array")


def _default_t_max(config: dict[str, Any]) -> float:
    if config.get("t_max") is not None:
        return float(config["t_max"])
    radius = config.get("radius") or math.sqrt(config["n_defenders"] / 10)
    return 20 * radius / config["intruder_speed"]


class PerimeterDefenseTask(Task):
    """BenchMARL ``Task`` enum of the game; its one member is ``PERIMETER_DEFENSE``."""

    PERIMETER_DEFENSE = None

    @staticmethod
    def associated_class() -> type[PerimeterDefenseClass]:
        return PerimeterDefenseClass

    @staticmethod
    def env_name() -> str:
        return "perimeter_defense"

    def get_from_yaml(self, path: str | None = None) -> PerimeterDefenseClass:
        """The task with the config of ``path`` (default: the YAML file inside the package)."""
        return PerimeterDefenseClass(name=self.name, config=load_config(path))


#: The experiment settings :func:`experiment_config` gives, against BenchMARL's defaults
#: (6,000 frames of 10 games a batch, 45 epochs of 400-frame minibatches: 675 gradient steps,
#: about a minute an iteration on one core at N = 10, nearly all of it in the updates).
FAST_SETTINGS: dict[str, Any] = {
    "on_policy_collected_frames_per_batch": 6000,
    "on_policy_n_envs_per_worker": 60,
    "on_policy_n_minibatch_iters": 10,
    "on_policy_minibatch_size": 1000,
    "prefer_continuous_actions": False,
}


def experiment_config(**changes: Any) -> Any:
    """BenchMARL's ``ExperimentConfig`` with this task's settings, then ``changes``.

    60 games stepped together (one batched environment), and PPO's usual 10 epochs of
    1,000-frame minibatches instead of BenchMARL's 45 epochs of 400 frames: about a fifth of
    the gradient work per iteration (:data:`FAST_SETTINGS`). Unknown names raise.
    """
    from benchmarl.experiment import ExperimentConfig

    config = ExperimentConfig.get_from_yaml()
    for name, value in {**FAST_SETTINGS, **changes}.items():
        if not hasattr(config, name):
            raise PerimeterDefenseError(f"ExperimentConfig has no setting {name!r}")
        setattr(config, name, value)
    return config


class GroupReturns(Callback):
    """Each group's mean episode return after every collection, printed and kept.

    BenchMARL's progress bar shows the mean over groups, which is about 0 when defenders and
    intruders (``agents: both``) play a zero-sum game; this shows them apart. Pass it as
    ``Experiment(..., callbacks=[GroupReturns()])``; ``history`` holds one dict per
    iteration, ``{group: mean return of the episodes that ended}`` (NaN if none ended).
    """

    def __init__(self, show: bool = True) -> None:
        super().__init__()
        self.show = show
        self.history: list[dict[str, float]] = []

    def on_batch_collected(self, batch: Any) -> None:
        ended = batch.get(("next", "done")).squeeze(-1)
        row = {}
        for group in self.experiment.group_map:
            # the episode's return, averaged over the group's agents, where an episode ends
            total = batch.get(("next", group, "episode_reward")).mean(dim=-2).squeeze(-1)
            done = total[ended]
            row[group] = float(done.mean()) if done.numel() else math.nan
        self.history.append(row)
        if self.show:
            parts = ", ".join(f"{g} {v:+.3f}" for g, v in row.items())
            print(f"iteration {len(self.history)}: mean return {parts}")


class CollectionTimes(Callback):
    """The process's CPU time (``time.process_time``) when each batch is collected.

    The gap between two stamps is one iteration: its training and the next collection
    (``perimeter_defense.experiments.benchmark_benchmarl`` times iterations with it).
    """

    def __init__(self) -> None:
        super().__init__()
        self.times: list[float] = []

    def on_batch_collected(self, batch: Any) -> None:
        self.times.append(time.process_time())

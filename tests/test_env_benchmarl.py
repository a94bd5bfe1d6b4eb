"""The BenchMARL task: its YAML config, and one tiny MAPPO iteration through ``Experiment``."""

from __future__ import annotations

import math

import pytest

pytest.importorskip("benchmarl", reason="benchmarl is not installed (the `benchmarl` extra)")

from benchmarl.algorithms import MappoConfig  # noqa: E402
from benchmarl.experiment import Experiment, ExperimentConfig  # noqa: E402
from benchmarl.models.mlp import MlpConfig  # noqa: E402

from perimeter_defense import PerimeterDefenseError  # noqa: E402
from perimeter_defense.env import OPTIONS  # noqa: E402
from perimeter_defense.env.benchmarl import (  # noqa: E402
    CONFIG_PATH,
    GroupReturns,
    PerimeterDefenseTask,
    TaskConfig,
    load_config,
)


def test_yaml_documents_every_option_and_only_options():
    text = CONFIG_PATH.read_text()
    config = load_config()
    assert set(config) == {f for f in TaskConfig.__dataclass_fields__}
    for key in config:
        assert key == "max_steps" or key in OPTIONS, key
        # each key sits under a comment line that explains it
        lines = text.splitlines()
        at = next(i for i, line in enumerate(lines) if line.startswith(f"{key}:"))
        assert lines[at - 1].startswith("#"), key


def test_unknown_task_option_raises(tmp_path):
    path = tmp_path / "task.yaml"
    path.write_text("n_defenders: 3\ncolour: red\n")
    with pytest.raises(PerimeterDefenseError, match="colour"):
        load_config(path)


def _experiment(tmp_path, agents: str, callbacks=None) -> Experiment:
    task = PerimeterDefenseTask.PERIMETER_DEFENSE.get_from_yaml()
    task.config.update(n_defenders=3, scenario="annulus", agents=agents, max_cycles=4)
    config = ExperimentConfig.get_from_yaml()
    config.max_n_iters = 1
    config.on_policy_collected_frames_per_batch = 16
    config.on_policy_n_envs_per_worker = 4
    config.on_policy_minibatch_size = 8
    config.on_policy_n_minibatch_iters = 1
    config.evaluation = True
    config.evaluation_interval = 16
    config.evaluation_episodes = 2
    config.render = False
    config.loggers = []
    config.create_json = False
    config.checkpoint_at_end = False
    config.save_folder = str(tmp_path)
    config.prefer_continuous_actions = False
    mlp = MlpConfig.get_from_yaml()
    mlp.num_cells = [16]
    return Experiment(
        task=task,
        algorithm_config=MappoConfig.get_from_yaml(),
        model_config=mlp,
        critic_model_config=mlp,
        seed=0,
        config=config,
        callbacks=callbacks,
    )


@pytest.mark.parametrize("agents", ["defenders", "both"])
def test_one_mappo_iteration_through_experiment(tmp_path, agents):
    returns = GroupReturns(show=False)
    experiment = _experiment(tmp_path, agents, callbacks=[returns])
    assert set(experiment.group_map) == (
        {"defender"} if agents == "defenders" else {"defender", "intruder"}
    )
    experiment.run()
    assert experiment.n_iters_performed == 1
    assert experiment.total_frames == 16
    # 4-step games: each of the 4 ended within the 16 frames, and each group has its return
    assert len(returns.history) == 1 and set(returns.history[0]) == set(experiment.group_map)
    assert all(math.isfinite(v) for v in returns.history[0].values())


def test_experiment_config_gives_the_tasks_settings_then_the_callers():
    from perimeter_defense.env.benchmarl import FAST_SETTINGS, experiment_config

    config = experiment_config(max_n_iters=3)
    for name, value in FAST_SETTINGS.items():
        assert getattr(config, name) == value
    assert config.max_n_iters == 3
    assert experiment_config(on_policy_n_minibatch_iters=45).on_policy_n_minibatch_iters == 45
    with pytest.raises(PerimeterDefenseError, match="no setting 'colour'"):
        experiment_config(colour="red")

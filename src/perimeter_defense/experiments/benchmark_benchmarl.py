"""Benchmark section of BenchMARL: CPU seconds of one MAPPO iteration on the task.

One iteration collects ``on_policy_collected_frames_per_batch`` frames (decision steps of
every game stepped together) and trains on them. BenchMARL's default experiment (45 epochs of
400-frame minibatches, 10 games a batch) is timed beside the task's own
(:func:`perimeter_defense.env.benchmarl.experiment_config`: 60 games, 10 epochs of 1,000
frames) in the same process, both with BenchMARL's default MAPPO and MLPs, one thread. The
time of an iteration is read between two collections (a callback stamps the process's CPU
time when each batch arrives), so building the experiment is left out.
"""

from __future__ import annotations

import tempfile
from typing import Any

from perimeter_defense.experiments.measure import Figures, Section, Target

N = 10
FRAMES = 6000


def _iteration_seconds(settings: dict[str, Any], iterations: int, quick: bool) -> float:
    """CPU seconds of one iteration: the mean gap between ``iterations + 1`` collections."""
    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment
    from benchmarl.models.mlp import MlpConfig

    from perimeter_defense.env.benchmarl import (
        CollectionTimes,
        PerimeterDefenseTask,
        experiment_config,
    )

    # an enum member of BenchMARL's Task (its value is None to the type checker)
    task = PerimeterDefenseTask.PERIMETER_DEFENSE.get_from_yaml()  # type: ignore[attr-defined]
    task.config.update(n_defenders=3 if quick else N)
    with tempfile.TemporaryDirectory() as folder:
        config = experiment_config(
            **settings,
            max_n_iters=iterations + 1,
            max_n_frames=None,
            evaluation=False,
            loggers=[],
            create_json=False,
            checkpoint_at_end=False,
            render=False,
            save_folder=folder,
        )
        stamps = CollectionTimes()
        mlp = MlpConfig.get_from_yaml()
        if quick:
            mlp.num_cells = [16]
        Experiment(
            task=task,
            algorithm_config=MappoConfig.get_from_yaml(),
            model_config=mlp,
            critic_model_config=mlp,
            seed=0,
            config=config,
            callbacks=[stamps],
        ).run()
    gaps = stamps.times[-1] - stamps.times[0]
    return gaps / max(len(stamps.times) - 1, 1)


def benchmarl_section(quick: bool) -> Figures:
    """One MAPPO iteration, BenchMARL's default experiment against the task's."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    frames = 64 if quick else FRAMES
    default = {  # BenchMARL's base_experiment.yaml
        "on_policy_collected_frames_per_batch": frames,
        "on_policy_n_envs_per_worker": 10,
        "on_policy_n_minibatch_iters": 45,
        "on_policy_minibatch_size": 400,
    }
    fast = {"on_policy_collected_frames_per_batch": frames}
    if quick:
        fast.update(on_policy_n_envs_per_worker=4, on_policy_minibatch_size=32)
    try:
        fast_s = _iteration_seconds(fast, 1 if quick else 2, quick)
        # --quick checks that the task's experiment runs; BenchMARL's default only at full size
        default_s = None if quick else _iteration_seconds(default, 1, quick)
    finally:
        torch.set_num_threads(threads)
    figures: Figures = {
        "defenders": 3 if quick else N,
        "frames_per_iteration": frames,
        "task_iteration_s": fast_s,
    }
    if default_s is not None:
        figures["default_iteration_s"] = default_s
        figures["task_vs_default"] = default_s / fast_s
    return figures


#: The section, for :data:`perimeter_defense.experiments.benchmark.LARGE_SECTIONS`.
SECTION = Section(
    "benchmarl",
    f"BenchMARL MAPPO on the task, N = {N}: CPU seconds of one {FRAMES:,}-frame iteration,"
    " BenchMARL's default experiment and the task's experiment_config, one thread",
    benchmarl_section,
    (Target("task_iteration_s", 20.0, False, "one MAPPO iteration, the task's config", "s"),),
)

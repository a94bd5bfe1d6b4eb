"""The Ray backend gives what the process pool gives: one local Ray for the module's tests,
so its start-up and its workers' imports are paid once."""

from __future__ import annotations

import json

import pytest

from perimeter_defense.experiments import evaluation as ev
from perimeter_defense.experiments import results
from perimeter_defense.learn.datagen import DatagenConfig, generate
from perimeter_defense.learn.shards import MANIFEST

ray = pytest.importorskip(
    "ray", reason="Ray is an optional extra: pip install 'perimeter-defense[ray]'"
)


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    # the backend leaves a session it did not start running, so both tests share this one
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, ignore_reinit_error=True)
    yield
    ray.shutdown()


def test_ray_and_the_process_pool_write_identical_shards(tmp_path):
    config = DatagenConfig(samples=40, shard_size=10, team_size=4, seed=2)
    generate(config, tmp_path / "local", workers=2)
    generate(config, tmp_path / "ray", workers=2, backend="ray")
    local = json.loads((tmp_path / "local" / MANIFEST).read_text())
    assert json.loads((tmp_path / "ray" / MANIFEST).read_text()) == local
    assert len(local["parts"]["initial-n4"]["shards"]) == 4
    for path in (tmp_path / "local").glob("*.npz"):
        assert (tmp_path / "ray" / path.name).read_bytes() == path.read_bytes()


def test_ray_and_the_process_pool_give_identical_rows():
    config = ev.EvaluationConfig.make(policies=("expert", "random"), sizes=(2, 4), trials=2)
    local = ev.evaluate(config, None, backend="local", workers=2, progress=False)
    remote = ev.evaluate(config, None, backend="ray", workers=2, progress=False)
    comparable = [[results.comparable(r) for r in rows] for rows in (local.rows, remote.rows)]
    assert comparable[0] == comparable[1]

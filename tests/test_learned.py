import numpy as np
import pytest

from perimeter_defense import cli
from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.learn.learned import GNNPolicy, MLPPolicy, default_checkpoint
from perimeter_defense.policies.registry import make_policy, policy_names
from perimeter_defense.policies.rollout import play
from perimeter_defense.sim.game import Game, GameConfig
from perimeter_defense.sim.perception import PerceptionConfig
from perimeter_defense.sim.scenarios import sample_scenario


def _valid_targets(game, targets):
    obs = game.observation()
    assert targets.shape == game.defender_alive.shape
    for b, i in zip(*np.nonzero(targets >= 0)):
        assert targets[b, i] in obs.candidates[b, i][obs.candidate_mask[b, i]]
    none = ~obs.candidate_mask.any(-1) | ~game.defender_alive
    assert (targets[none] == -1).all()


def test_generate_train_simulate_end_to_end(tmp_path, capsys):
    data, run = tmp_path / "data", tmp_path / "run"
    assert (
        cli.main(
            [
                "generate",
                "--samples",
                "60",
                "--team-size",
                "4",
                "--out",
                str(data),
                "--shard-size",
                "30",
                "--workers",
                "1",
                "--no-progress",
            ]
        )
        == 0
    )
    assert "masked out of the loss" in capsys.readouterr().out
    assert (
        cli.main(
            [
                "generate",
                "--samples",
                "20",
                "--team-size",
                "4",
                "--out",
                str(data),
                "--workers",
                "1",
                "--dagger-policy",
                "random",
                "--no-progress",
            ]
        )
        == 0
    )
    assert (
        cli.main(
            [
                "train",
                "--data",
                str(data),
                "--model",
                "gnn-paper",
                "--out",
                str(run),
                "--epochs",
                "2",
                "--batch-size",
                "8",
                "--hops",
                "2",
                "--no-progress",
                "--export",
                str(tmp_path / "small.pt"),
            ]
        )
        == 0
    )
    assert (
        cli.main(
            [
                "train",
                "--data",
                str(data),
                "--model",
                "gnn-paper",
                "--out",
                str(run),
                "--epochs",
                "2",
                "--batch-size",
                "8",
                "--hops",
                "2",
                "--no-progress",
                "--resume",
            ]
        )
        == 0
    )
    capsys.readouterr()
    assert (
        cli.main(
            [
                "simulate",
                "--policy",
                "gnn-paper",
                "--checkpoint",
                str(tmp_path / "small.pt"),
                "--team-size",
                "4",
                "--games",
                "2",
                "--json",
                "--no-progress",
            ]
        )
        == 0
    )
    assert '"policy": "gnn-paper"' in capsys.readouterr().out
    assert (
        cli.main(
            [
                "simulate",
                "--policy",
                "mlp",
                "--checkpoint",
                str(run / "best.pt"),
                "--team-size",
                "4",
                "--no-progress",
            ]
        )
        == 2
    )  # a gnn checkpoint


def test_bad_cli_input_is_a_one_line_error(tmp_path, capsys):
    assert (
        cli.main(
            [
                "train",
                "--data",
                str(tmp_path / "none"),
                "--out",
                str(tmp_path / "r"),
                "--no-progress",
            ]
        )
        == 2
    )
    assert "error" in capsys.readouterr().err
    assert (
        cli.main(
            [
                "generate",
                "--samples",
                "5",
                "--out",
                str(tmp_path / "d"),
                "--dagger-round",
                "2",
                "--no-progress",
            ]
        )
        == 2
    )


@pytest.mark.parametrize("cls", [GNNPolicy, MLPPolicy])
def test_shipped_policies_give_valid_targets_at_every_size(cls):
    assert default_checkpoint(cls.kind).exists()
    assert default_checkpoint(cls.kind).stat().st_size < 1_000_000
    policy = cls()
    for n in (1, 3, 10, 30):
        game = Game(sample_scenario(n, seed=n, games=2))
        policy.reset(game, np.random.default_rng(0))
        _valid_targets(game, policy.act(game))


def test_learned_policies_are_registered_and_play():
    assert {"gnn", "mlp"} <= set(policy_names())
    result = play(
        sample_scenario(6, seed=1, games=2), make_policy("gnn"), GameConfig(replan_every=5)
    )
    assert (result.captures + result.intrusions + result.unresolved == 6).all()
    with pytest.raises(PerimeterDefenseError):
        make_policy("gnn", checkpoint="/nonexistent/gnn.pt")


def test_policy_uses_its_own_sensing_when_the_game_senses_differently():
    game = Game(sample_scenario(8, seed=2), perception=PerceptionConfig(n_intruder_features=3))
    targets = make_policy("gnn").act(game)
    assert targets.shape == (1, 8) and (targets < 8).all()


def test_catchable_only_never_chases_a_lost_pair():
    game = Game(sample_scenario(12, seed=4, games=3))
    targets = GNNPolicy(catchable="only").act(game)
    p = game.payoffs()
    b, i = np.nonzero(targets >= 0)
    assert (p[b, i, targets[b, i]] < 0).all()
    with pytest.raises(PerimeterDefenseError):
        GNNPolicy(catchable="sometimes")


def test_the_built_in_negotiation_is_opt_in():
    hops = GNNPolicy().model.config.hops
    gnn, mlp = GNNPolicy(negotiation_rounds=2 * hops), MLPPolicy()
    assert (gnn.negotiation_rounds, gnn.negotiation_reach) == (2 * hops, hops)
    assert mlp.negotiation_rounds == 0 and GNNPolicy().negotiation_rounds == 0
    # negotiation only ever removes shared winning pursuits between defenders that talk
    game = Game(sample_scenario(30, seed=5, games=2))
    alone = GNNPolicy(negotiation_rounds=0)
    alone.reset(game, np.random.default_rng(0))
    gnn.reset(game, np.random.default_rng(0))
    p = game.payoffs()

    def distinct_wins(targets):
        return sum(
            len({t for i, t in enumerate(targets[b]) if t >= 0 and p[b, i, t] < 0})
            for b in range(2)
        )

    assert distinct_wins(gnn.act(game)) >= distinct_wins(alone.act(game))
    for bad in ({"negotiation_rounds": -1}, {"negotiation_reach": 0}):
        with pytest.raises(PerimeterDefenseError, match="negotiation"):
            GNNPolicy(**bad)


@pytest.mark.parametrize("n, m", [(0, 2), (2, 0)])
@pytest.mark.parametrize("kind", ["gnn", "mlp"])
def test_learned_policies_with_an_empty_side_hold(kind, n, m):
    from perimeter_defense import Scenario, make_policy

    defenders = np.tile([0.0, 0.5], (1, n, 1)).reshape(1, n, 2)
    intruders = np.tile([3.0, 0.0], (1, m, 1)).reshape(1, m, 2)
    result = play(Scenario(1.0, defenders, intruders), make_policy(kind))
    assert int(result.captures[0]) == 0

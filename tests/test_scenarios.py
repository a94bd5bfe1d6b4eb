"""Scenario sampling and scenario files."""

from __future__ import annotations

import numpy as np
import pytest

from perimeter_defense import PerimeterDefenseError, load_scenario, sample_scenario, save_scenario
from perimeter_defense.sim.scenarios import ScenarioConfig, radius_for


def test_paper_setup():
    s = sample_scenario(40, seed=3, games=4)
    assert s.radius == pytest.approx(2.0)
    assert s.defenders.shape == (4, 40, 2) and s.intruders.shape == (4, 40, 2)
    r = np.hypot(s.intruders[..., 0], s.intruders[..., 1])
    assert (r > s.radius).all() and (np.abs(s.intruders) <= 5 * s.radius).all()
    assert (s.defenders[..., 1] >= 0).all() and (s.defenders[..., 1] <= np.pi / 2).all()


def test_game_k_is_seed_plus_k():
    batch = sample_scenario(10, seed=0, games=5)
    single = sample_scenario(10, seed=3, games=1)
    np.testing.assert_array_equal(batch.defenders[3], single.defenders[0])
    np.testing.assert_array_equal(batch.intruders[3], single.intruders[0])


def test_defenders_are_uniform_by_area():
    s = sample_scenario(2000, seed=0, radius=1.0)
    # sin(elevation) uniform on [0, 1]: mean 1/2
    assert np.sin(s.defenders[0, :, 1]).mean() == pytest.approx(0.5, abs=0.03)


def test_annulus_variant():
    s = sample_scenario(500, seed=1, config=ScenarioConfig(name="annulus"))
    r = np.hypot(s.intruders[..., 0], s.intruders[..., 1]) / s.radius
    assert (r > 1).all() and (r < 3).all()
    # uniform by area: the mean of r^2 is the middle of [1, 9]
    assert (r**2).mean() == pytest.approx(5.0, abs=0.3)


def test_rectangular_teams_and_radius():
    s = sample_scenario(7, 3, seed=0)
    assert s.n_defenders == 7 and s.n_intruders == 3
    assert s.radius == pytest.approx(radius_for(7))


def test_round_trip(tmp_path):
    s = sample_scenario(6, 4, seed=2)
    s.overrides["dt"] = 0.005
    path = tmp_path / "scenario.json"
    save_scenario(s, path)
    again = load_scenario(path)
    np.testing.assert_allclose(again.defenders, s.defenders)
    np.testing.assert_allclose(again.intruders, s.intruders)
    assert again.radius == s.radius and again.overrides == {"dt": 0.005}


@pytest.mark.parametrize(
    "text, message",
    [
        ("{", "not valid JSON"),
        ("[1, 2]", "JSON object"),
        ('{"radius": 1, "defenders": [[0, 0.1]]}', "lacks the key 'intruders'"),
        ('{"radius": 1, "defenders": [[0, 0.1]], "intruders": [[2, 0]], "foo": 1}', "unknown key"),
        ('{"radius": "x", "defenders": [[0, 0.1]], "intruders": [[2, 0]]}', "must be a number"),
        ('{"radius": 1, "defenders": [[0]], "intruders": [[2, 0]]}', "pairs"),
        ('{"radius": 1, "defenders": [[0, 0.1]], "intruders": [[0.5, 0]]}', "not outside"),
        ('{"radius": 1, "defenders": [[0, 3]], "intruders": [[2, 0]]}', "elevation"),
        ('{"radius": 0, "defenders": [[0, 0.1]], "intruders": [[2, 0]]}', "radius"),
        ('{"radius": 1, "defenders": [[0, 0.1]], "intruders": [[2, 0]], "dt": -1}', "dt"),
        ('{"radius": 1, "defenders": [[0, NaN]], "intruders": [[2, 0]]}', "finite"),
        ('{"radius": 1, "defenders": [], "intruders": [[2, 0]]}', "lists no defenders"),
        ('{"radius": 1, "defenders": [], "intruders": []}', "lists no defenders"),
        (
            '{"radius": 1, "defenders": [[0, 0.1]], "intruders": [[2, 0]], "radius": 2}',
            "the key 'radius' is given twice",
        ),
    ],
)
def test_malformed_files_are_rejected(tmp_path, text, message):
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(PerimeterDefenseError, match=message):
        load_scenario(path)


def test_truncated_file_is_rejected(tmp_path):
    s = sample_scenario(5, seed=0)
    path = tmp_path / "s.json"
    save_scenario(s, path)
    text = path.read_text()
    path.write_text(text[: len(text) // 2])
    with pytest.raises(PerimeterDefenseError):
        load_scenario(path)


def test_missing_file_and_unknown_family(tmp_path):
    with pytest.raises(PerimeterDefenseError, match="does not exist"):
        load_scenario(tmp_path / "nope.json")
    with pytest.raises(PerimeterDefenseError, match="unknown scenario"):
        sample_scenario(5, config=ScenarioConfig(name="donut"))

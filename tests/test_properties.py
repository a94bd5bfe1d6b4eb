"""Property-based tests (hypothesis) of the solver and the game, and numerical edge cases."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from perimeter_defense import (
    Game,
    GameConfig,
    PerceptionConfig,
    Scenario,
    expert_assignment,
    make_policy,
    observe,
    payoff_matrix,
    play,
    sample_scenario,
    solve_pairs,
)
from perimeter_defense.sim.geometry import wrap_angle
from perimeter_defense.sim.outcome import CAPTURED, INTRUDED, UNRESOLVED

# derandomized: the same examples on every run, so `make test` cannot turn flaky
FAST = settings(
    max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
GAMES = settings(
    max_examples=12, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)

angles = st.floats(-np.pi, np.pi, allow_nan=False)
elevations = st.floats(0.0, np.pi / 2, allow_nan=False)
radii = st.floats(0.2, 5.0, allow_nan=False)
# intruder distance in units of R; 1 + 1e-9 reaches right down to the base circle
rhos = st.floats(1.0 + 1e-9, 6.0, allow_nan=False)
speed_ratios = st.floats(0.5, 1.5, allow_nan=False)


def _payoff_reference(theta, psi_d, phi_d, r, psi_a, radius, nu):
    """paper eq. (3) written out: great-circle time minus straight-line time, v_D = 1."""
    tau_d = radius * np.arccos(np.clip(np.cos(phi_d) * np.cos(theta), -1.0, 1.0))
    # |A - B|^2 = (r - R)^2 + 4 r R sin^2(x / 2): no cancellation next to the base circle
    x = psi_a - psi_d - theta
    tau_a = np.sqrt((r - radius) ** 2 + 4 * r * radius * np.sin(x / 2) ** 2) / nu
    return tau_d - tau_a


# The solver's r^2 + R^2 - 2 r R cos(x) loses half its digits within ~1e-8 R of the base
# circle: its payoffs there are good to about sqrt(2 * machine epsilon) R / nu.
NEAR_CIRCLE = 1e-7


def _angle_gap(a, b):
    return np.abs(wrap_angle(np.asarray(a) - np.asarray(b)))


# -- the one-on-one solver ------------------------------------------------------------------


@FAST
@given(psi_d=angles, phi_d=elevations, rho=rhos, psi_a=angles, radius=radii, nu=speed_ratios)
def test_solver_is_the_global_max_over_the_visible_arc(psi_d, phi_d, rho, psi_a, radius, nu):
    r = rho * radius
    intruder = r * np.array([np.cos(psi_a), np.sin(psi_a)])
    azimuth, payoff = solve_pairs(np.array([psi_d, phi_d]), intruder, radius, nu)
    rel = float(wrap_angle(psi_a - psi_d))
    half = np.arccos(min(1.0, 1.0 / rho))
    grid = rel + np.linspace(-half, half, 20001)
    dense = _payoff_reference(grid, psi_d, phi_d, r, psi_a, radius, nu).max()
    assert payoff >= dense - NEAR_CIRCLE * radius
    # the returned point lies on the visible arc and its payoff is the one reported
    theta = float(wrap_angle(azimuth - psi_d))
    assert _angle_gap(theta, rel) <= half + 1e-9
    assert payoff == pytest.approx(
        _payoff_reference(theta, psi_d, phi_d, r, psi_a, radius, nu), abs=NEAR_CIRCLE * radius
    )


def test_solver_looks_past_a_zero_slope_at_the_radial_point():
    # psi = 0 with the defender on the base circle: theta = 0 is a stationary point (a kink of
    # tau_D) but not the maximum, which lies a little to the side
    azimuth, payoff = solve_pairs(np.array([0.0, 0.0]), np.array([1.015625, 0.0]), 1.0, 0.5)
    half = np.arccos(1 / 1.015625)
    grid = np.linspace(-half, half, 200001)
    dense = _payoff_reference(grid, 0.0, 0.0, 1.015625, 0.0, 1.0, 0.5).max()
    assert payoff == pytest.approx(dense, abs=1e-9)
    assert abs(azimuth) > 1e-3


def test_solver_finds_the_kink_at_the_antipode():
    # a defender on the base circle reaches the antipodal breaching point either way round, so
    # tau_D has a kink there and the payoff's maximum can sit on it (the slope jumps)
    azimuth, payoff = solve_pairs(np.array([2.0, 0.0]), np.array([3.0, 0.0]), 1.0)
    assert payoff == pytest.approx(np.pi - np.sqrt(10 - 6 * np.cos(np.pi - 2)), abs=1e-12)
    assert _angle_gap(azimuth, 2.0 + np.pi) < 1e-12


@FAST
@given(psi_d=angles, phi_d=elevations, rho=rhos, psi_a=angles, radius=radii, nu=speed_ratios)
def test_mirror_symmetry(psi_d, phi_d, rho, psi_a, radius, nu):
    # reflecting the scene across the x-axis negates azimuths and keeps payoffs; psi = 0 and
    # psi = pi are ties the solver breaks to one side, so they are left out
    rel = float(wrap_angle(psi_a - psi_d))
    assume(1e-6 < abs(rel) < np.pi - 1e-6)
    r = rho * radius
    intruder = r * np.array([np.cos(psi_a), np.sin(psi_a)])
    a, p = solve_pairs(np.array([psi_d, phi_d]), intruder, radius, nu)
    mirrored = intruder * np.array([1.0, -1.0])
    a_m, p_m = solve_pairs(np.array([-psi_d, phi_d]), mirrored, radius, nu)
    assert _angle_gap(a_m, -a) < 1e-7
    assert p_m == pytest.approx(p, abs=1e-9 * radius)


@FAST
@given(
    psi_d=angles, phi_d=elevations, rho=rhos, psi_a=angles, radius=radii, scale=st.floats(0.1, 10.0)
)
def test_payoffs_scale_with_the_radius_at_equal_speeds(psi_d, phi_d, rho, psi_a, radius, scale):
    intruder = rho * radius * np.array([np.cos(psi_a), np.sin(psi_a)])
    defender = np.array([psi_d, phi_d])
    a, p = solve_pairs(defender, intruder, radius, 1.0)
    a_s, p_s = solve_pairs(defender, scale * intruder, scale * radius, 1.0)
    assert p_s == pytest.approx(scale * p, abs=NEAR_CIRCLE * scale * radius)
    # the optimum is unique off the ties, so the breaching point does not move either
    # (close to the base circle the visible arc is tiny and the payoff flat on it)
    rel = float(wrap_angle(psi_a - psi_d))
    if 1e-6 < abs(rel) < np.pi - 1e-6 and rho > 1.001:
        assert _angle_gap(a_s, a) < 1e-6


@FAST
@given(n=st.integers(0, 5), m=st.integers(0, 5), seed=st.integers(0, 10_000))
def test_payoff_matrix_matches_pairwise_solves(n, m, seed):
    sc = sample_scenario(n, m, seed=seed, radius=1.0)
    p = payoff_matrix(sc.defenders[0], sc.intruders[0], 1.0)
    assert p.shape == (n, m)
    for i in range(n):
        for j in range(m):
            assert p[i, j] == solve_pairs(sc.defenders[0, i], sc.intruders[0, j], 1.0)[1]


# -- game invariants ------------------------------------------------------------------------


@GAMES
@given(
    n=st.integers(0, 4),
    m=st.integers(0, 4),
    seed=st.integers(0, 10_000),
    policy=st.sampled_from(["expert", "greedy", "random"]),
    strategy=st.sampled_from(["matched", "threat", "radial"]),
    family=st.sampled_from(["paper", "annulus"]),
    nu=st.sampled_from([0.5, 1.0, 1.5]),
)
def test_game_invariants(n, m, seed, policy, strategy, family, nu):
    from perimeter_defense.sim.scenarios import ScenarioConfig

    scenario = sample_scenario(n, m, seed=seed, config=ScenarioConfig(name=family))
    config = GameConfig(
        intruder_speed=nu, intruder_strategy=strategy, t_max=3.0, dt=0.01 / max(nu, 1.0)
    )
    game = Game(scenario, config, PerceptionConfig())
    pol = make_policy(policy)
    pol.reset(game, np.random.default_rng(seed))
    alive_d, alive_a = n, m
    steps = 0
    while not game.done.all() and steps < 300:
        game.step(pol.act(game))
        steps += 1
        phi = game.defenders[..., 1]
        assert ((phi >= 0) & (phi <= np.pi / 2)).all()
        r = np.hypot(game.intruders[..., 0], game.intruders[..., 1])
        assert (r[game.intruder_alive] > game.radius).all()
        assert np.isfinite(game.defenders).all() and np.isfinite(game.intruders).all()
        now_d, now_a = int(game.defender_alive.sum()), int(game.intruder_alive.sum())
        assert now_d <= alive_d and now_a <= alive_a
        alive_d, alive_a = now_d, now_a
    result = game.result()
    assert result.captures[0] + result.intrusions[0] + result.unresolved[0] == m
    assert set(np.unique(result.outcome)) <= {CAPTURED, INTRUDED, UNRESOLVED}
    # captures are one-to-one: each capture consumed exactly one defender
    assert n - alive_d == result.captures[0]
    capturers = result.captured_by[0][result.outcome[0] == CAPTURED]
    assert len(set(capturers.tolist())) == len(capturers)
    assert not game.defender_alive[0, capturers].any()


@GAMES
@given(n=st.integers(1, 6), seed=st.integers(0, 10_000))
def test_expert_captures_at_least_its_prediction_mostly(n, seed):
    # rules section 3 oracle: captures >= negative pairs of the t = 0 matching (nearly always)
    sc = sample_scenario(n, seed=seed)
    p = payoff_matrix(sc.defenders[0], sc.intruders[0], sc.radius)
    targets = expert_assignment(p)
    predicted = int((targets >= 0).sum())
    caught = int(play(sc, make_policy("expert")).captures[0])
    assert caught >= predicted - 1


# -- numerical edge cases -------------------------------------------------------------------


@FAST
@given(psi_d=angles, psi_a=angles, phi_d=elevations, radius=radii)
def test_intruder_on_the_base_circle(psi_d, psi_a, phi_d, radius):
    intruder = radius * np.array([np.cos(psi_a), np.sin(psi_a)])
    a, p = solve_pairs(np.array([psi_d, phi_d]), intruder, radius)
    assert np.isfinite(p)
    # the only visible point is right below it, the intruder needs no time to get there
    # (r / R may round to just above 1, leaving a visible arc of ~sqrt(2 eps) radians)
    assert _angle_gap(a, psi_a) < 1e-7
    expected = radius * np.arccos(np.cos(phi_d) * np.cos(wrap_angle(psi_a - psi_d)))
    assert p == pytest.approx(expected, abs=NEAR_CIRCLE * radius)


@FAST
@given(psi_d=angles, psi_a=angles, rho=rhos, radius=radii)
def test_defender_at_the_top_faces_the_radial_point(psi_d, psi_a, rho, radius):
    intruder = rho * radius * np.array([np.cos(psi_a), np.sin(psi_a)])
    a, p = solve_pairs(np.array([psi_d, np.pi / 2]), intruder, radius)
    assert _angle_gap(a, psi_a) < 1e-6
    assert p == pytest.approx(radius * (np.pi / 2 - (rho - 1.0)), abs=NEAR_CIRCLE * radius)


@FAST
@given(psi=angles, radius=radii, eps=st.floats(1e-12, 1e-3))
def test_defender_on_the_base_circle_at_the_intruders_foot(psi, radius, eps):
    # coincident ground positions: defender on the base circle, intruder just outside it
    intruder = radius * (1 + eps) * np.array([np.cos(psi), np.sin(psi)])
    a, p = solve_pairs(np.array([psi, 0.0]), intruder, radius)
    assert np.isfinite(a) and np.isfinite(p)
    assert p <= NEAR_CIRCLE * radius


def test_intruder_exactly_on_the_base_circle_is_accepted_by_the_solver():
    a, p = solve_pairs(np.array([0.0, 0.0]), np.array([1.0, 0.0]), 1.0)
    assert a == 0.0 and p == 0.0


def test_psi_equal_pi_is_a_deterministic_tie():
    first = solve_pairs(np.array([0.0, 0.3]), np.array([-2.0, 0.0]), 1.0)
    again = solve_pairs(np.array([0.0, 0.3]), np.array([-2.0, 0.0]), 1.0)
    assert first == again
    mirrored = solve_pairs(np.array([0.0, 0.3]), np.array([-2.0, -0.0]), 1.0)
    assert first[1] == pytest.approx(mirrored[1])


def test_coincident_defenders_and_intruders_capture_one_to_one():
    just_out = np.nextafter(1.0, 2.0)
    scenario = Scenario(1.0, np.zeros((1, 3, 2)), np.array([[[just_out, 0.0]] * 2]))
    result = play(scenario, make_policy("expert"))
    assert result.captures[0] == 2 and result.intrusions[0] == 0
    assert sorted(result.captured_by[0].tolist()) == [0, 1]  # nearest pairs, lowest index first


def test_coincident_defenders_communicate():
    obs = observe(
        np.zeros((1, 3, 2)),
        np.full((1, 2, 2), 2.0),
        1.0,
        np.ones((1, 3), bool),
        np.ones((1, 2), bool),
    )
    assert obs.adjacency[0].sum() == 6
    assert np.isfinite(obs.shift).all() and np.isfinite(obs.defender_features).all()
    np.testing.assert_array_equal(obs.defender_features[0][obs.neighbour_mask[0]], 0.0)


def test_defenders_at_the_top_play_to_the_end():
    scenario = Scenario(1.0, np.array([[[0.0, np.pi / 2]] * 3]), np.array([[[2.0, 0.0]] * 3]))
    for policy in ("expert", "greedy", "random"):
        result = play(scenario, make_policy(policy))
        assert result.captures[0] + result.intrusions[0] + result.unresolved[0] == 3
        phi = result.defenders[0, :, 1]
        assert ((phi >= 0) & (phi <= np.pi / 2)).all()


@pytest.mark.parametrize("n, m", [(0, 3), (3, 0), (0, 0), (1, 1), (1, 0), (0, 1)])
@pytest.mark.parametrize("policy", ["expert", "greedy", "random"])
@pytest.mark.parametrize("strategy", ["matched", "threat", "radial"])
def test_empty_teams_and_single_agents(n, m, policy, strategy):
    scenario = sample_scenario(n, m, seed=3)
    result = play(scenario, make_policy(policy), GameConfig(intruder_strategy=strategy))
    assert result.captures[0] + result.intrusions[0] + result.unresolved[0] == m
    if n == 0:
        assert result.intrusions[0] == m  # nobody defends: every intruder gets in
    if m == 0:
        assert result.steps[0] == 0


@pytest.mark.parametrize("n, m", [(0, 4), (4, 0), (0, 0), (1, 1)])
def test_perception_of_empty_teams(n, m):
    sc = sample_scenario(n, m, seed=0)
    obs = observe(
        sc.defenders, sc.intruders, sc.radius, np.ones((1, n), bool), np.ones((1, m), bool)
    )
    assert obs.candidates.shape == (1, n, 10)
    assert obs.shift.shape == (1, n, n)
    assert payoff_matrix(sc.defenders[0], sc.intruders[0], sc.radius).shape == (n, m)
    assert expert_assignment(np.zeros((n, m))).shape == (n,)

"""Quadrotor defenders against point defenders: what the paper's control module costs.

Three measurements, written by :func:`robot_study` (``scripts/quadrotor_study.py`` runs it):

1. **Captures.** For every policy, team size ``N`` and capture radius ``eps``, the same
   ``trials`` scenarios (trial ``t`` is ``sample_scenario(N, seed=seed + t)``, as in
   ``evaluate``) played with point defenders and with quadrotors (``sim.quadrotor``); the ratio
   of their captures, the tracking error and the dome violations.
2. **Tracking against v_D.** One vehicle following a point that runs at ``v_D`` along a great
   circle from base to base (the start from rest is a transient, the second half is steady).
3. **Games against v_D.** The expert at ``N = 10`` with both speeds scaled by the same factor
   (``nu`` unchanged), point against quadrotor.

Re-planning follows ``evaluate``: the expert every 10 steps, the learned policies every step.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.experiments.evaluation import _one_torch_thread
from perimeter_defense.policies.registry import make_policy, policy_spec
from perimeter_defense.policies.rollout import play
from perimeter_defense.sim.game import GameConfig
from perimeter_defense.sim.quadrotor import (
    QuadrotorConfig,
    VehicleModel,
    track_great_circle,
    vehicle_params,
)
from perimeter_defense.sim.scenarios import sample_scenario


@dataclass(frozen=True)
class RobotStudyConfig:
    """What the study plays."""

    policies: tuple[str, ...] = ("expert", "gnn")
    sizes: tuple[int, ...] = (10, 20, 40)
    capture_radii: tuple[float, ...] = (0.02, 0.05, 0.1, 0.2)
    trials: int = 10
    seed: int = 0
    speeds: tuple[float, ...] = (0.25, 0.5, 1.0, 1.5, 2.0)
    """v_D of the tracking study (m/s)."""
    game_speeds: tuple[float, ...] = (0.5, 1.0, 1.5, 2.0)
    """v_D (= v_A) of the games against speed (expert, N = 10, eps = game_speed_radius)."""
    game_speed_radius: float = 0.1

    def __post_init__(self) -> None:
        if not self.policies or not self.sizes or not self.capture_radii:
            raise PerimeterDefenseError("the study needs policies, sizes and capture radii")
        if self.trials < 1:
            raise PerimeterDefenseError(f"trials must be >= 1; got {self.trials}")


def _play(
    policy: str, size: int, trials: int, seed: int, config: GameConfig
) -> tuple[dict[str, Any], float]:
    scenario = sample_scenario(size, seed=seed, games=trials)
    start = time.perf_counter()
    with _one_torch_thread():
        result = play(scenario, make_policy(policy), config, seed=seed)
    return result.summary(), time.perf_counter() - start


def _row(policy: str, size: int, eps: float, summary: dict[str, Any], wall: float, trials: int):
    return {
        "policy": policy,
        "team_size": size,
        "capture_radius": eps,
        "dynamics": summary["dynamics"],
        "captures": summary["captures"],
        "intruders": size * trials,
        "max_tracking_error": summary["max_tracking_error"],
        "mean_tracking_error": summary["mean_tracking_error"],
        "dome_violations": summary["dome_violations"],
        "wall_clock": wall,
    }


def robot_study(
    config: RobotStudyConfig = RobotStudyConfig(),
    out: str | Path | None = None,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Run the study; with ``out``, write ``quadrotor.json``, ``quadrotor.md`` and
    ``quadrotor.png`` there. Returns the JSON-ready data."""
    model = VehicleModel(vehicle_params(QuadrotorConfig().vehicle))
    rows: list[dict[str, Any]] = []
    for size in config.sizes:
        for policy in config.policies:
            replan = policy_spec(policy).replan_every
            for eps in config.capture_radii:
                for dynamics in ("point", "quadrotor"):
                    game = GameConfig(
                        capture_radius=eps, replan_every=replan, defender_dynamics=dynamics
                    )
                    summary, wall = _play(policy, size, config.trials, config.seed, game)
                    rows.append(_row(policy, size, eps, summary, wall, config.trials))
                    log(
                        f"{policy} N={size} eps={eps} {dynamics}: {summary['captures']} captures"
                        f" ({wall:.1f} s)"
                    )
    tracking = []
    for speed in config.speeds:
        run = track_great_circle(speed)
        tracking.append({k: v for k, v in run.items() if k != "errors"} | {"speed": speed})
        log(f"great circle at {speed} m/s: steady {run['late_mean']:.4f} m, max {run['max']:.3f} m")
    speed_rows = []
    for speed in config.game_speeds:
        for dynamics in ("point", "quadrotor"):
            game = GameConfig(
                defender_speed=speed,
                intruder_speed=speed,
                capture_radius=config.game_speed_radius,
                replan_every=policy_spec("expert").replan_every,
                defender_dynamics=dynamics,
            )
            summary, wall = _play("expert", 10, config.trials, config.seed, game)
            row = _row("expert", 10, config.game_speed_radius, summary, wall, config.trials)
            speed_rows.append(row | {"speed": speed})
            log(f"expert at v_D={speed} {dynamics}: {summary['captures']} captures")
    data = {
        "config": asdict(config),
        "vehicle": {
            "name": QuadrotorConfig().vehicle,
            "mass": model.mass,
            "thrust_to_weight": model.thrust_to_weight,
            "substeps": QuadrotorConfig().substeps,
            "dome_margin": QuadrotorConfig().dome_margin,
        },
        "games": rows,
        "ratios": capture_ratios(rows),
        "tracking": tracking,
        "speed_games": speed_rows,
    }
    if out is not None:
        folder = Path(out)
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "quadrotor.json").write_text(json.dumps(data, indent=1))
        (folder / "quadrotor.md").write_text(study_markdown(data))
        save_figure(plot_study(data), folder / "quadrotor.png")
    return data


def capture_ratios(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Quadrotor captures over point captures per (policy, N, eps), with both counts."""
    point = {
        (r["policy"], r["team_size"], r["capture_radius"]): r
        for r in rows
        if r["dynamics"] == "point"
    }
    out = []
    for r in rows:
        key = (r["policy"], r["team_size"], r["capture_radius"])
        if r["dynamics"] != "quadrotor" or key not in point:
            continue
        p = point[key]["captures"]
        out.append(
            {
                "policy": key[0],
                "team_size": key[1],
                "capture_radius": key[2],
                "point": p,
                "quadrotor": r["captures"],
                "ratio": r["captures"] / p if p else float("nan"),
                "mean_tracking_error": r["mean_tracking_error"],
                "max_tracking_error": r["max_tracking_error"],
                "dome_violations": r["dome_violations"],
                "wall_clock": r["wall_clock"],
            }
        )
    return out


def study_markdown(data: dict[str, Any]) -> str:
    """The study's tables as Markdown."""
    v = data["vehicle"]
    trials = data["config"]["trials"]
    lines = [
        "# Quadrotor defenders",
        "",
        f"Vehicle: RotorPy `{v['name']}` ({v['mass'] * 1000:.0f} g, thrust-to-weight "
        f"{v['thrust_to_weight']:.2f}), SE(3) controller at {v['substeps']} substeps per game "
        f"step; dome violation: more than {v['dome_margin']} m inside the dome. {trials} "
        "scenarios per cell.",
        "",
        "| policy | N | eps (m) | point | quadrotor | ratio | mean / max tracking error (m) "
        "| dome violations | wall (s) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in data["ratios"]:
        lines.append(
            f"| {r['policy']} | {r['team_size']} | {r['capture_radius']} | {r['point']} | "
            f"{r['quadrotor']} | {r['ratio']:.2f} | {r['mean_tracking_error']:.3f} / "
            f"{r['max_tracking_error']:.3f} | {r['dome_violations']} | {r['wall_clock']:.0f} |"
        )
    lines += [
        "",
        "Great-circle tracking from rest (R = 1 m, base to base):",
        "",
        "| v_D (m/s) | max error (m) | steady error (m) | dome violations |",
        "|---|---|---|---|",
    ]
    for t in data["tracking"]:
        lines.append(
            f"| {t['speed']} | {t['max']:.3f} | {t['late_mean']:.4f} | {t['dome_violations']} |"
        )
    lines += [
        "",
        "Expert at N = 10, both speeds scaled (nu = 1):",
        "",
        "| v_D (m/s) | point | quadrotor | mean / max tracking error (m) | dome violations |",
        "|---|---|---|---|---|",
    ]
    rows = data["speed_games"]
    for p, q in zip(rows[0::2], rows[1::2]):
        lines.append(
            f"| {q['speed']} | {p['captures']} | {q['captures']} | "
            f"{q['mean_tracking_error']:.3f} / {q['max_tracking_error']:.3f} | "
            f"{q['dome_violations']} |"
        )
    return "\n".join(lines) + "\n"


def plot_study(data: dict[str, Any]) -> Figure:
    """Three panels: capture ratio against eps, tracking error against v_D, captures against
    v_D."""
    fig = Figure(figsize=(13.5, 4.2))
    FigureCanvasAgg(fig)
    ax1, ax2, ax3 = fig.subplots(1, 3)
    styles = {"expert": "-", "gnn": "--"}
    sizes = sorted({r["team_size"] for r in data["ratios"]})
    colors = dict(zip(sizes, ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple")))
    for policy in sorted({r["policy"] for r in data["ratios"]}):
        for size in sizes:
            rs = [r for r in data["ratios"] if r["policy"] == policy and r["team_size"] == size]
            ax1.plot(
                [r["capture_radius"] for r in rs],
                [r["ratio"] for r in rs],
                styles.get(policy, ":"),
                marker="o",
                color=colors.get(size),
                label=f"{policy}, N = {size}",
            )
    ax1.axhline(0.75, color="grey", lw=0.8, ls=":")
    ax1.set_xscale("log")
    radii = sorted({r["capture_radius"] for r in data["ratios"]})
    ax1.set_xticks(radii, [f"{r:g}" for r in radii])
    ax1.minorticks_off()
    ax1.set_xlabel("capture radius eps (m)")
    ax1.set_ylabel("captures: quadrotor / point")
    ax1.set_title("Captures kept by quadrotors (solid expert, dashed gnn)", fontsize=10)
    ax1.legend(fontsize=7, ncol=2)
    ax1.grid(alpha=0.3)

    t = data["tracking"]
    speeds = [r["speed"] for r in t]
    ax2.plot(speeds, [r["late_mean"] for r in t], "o-", label="great circle, steady")
    ax2.plot(speeds, [r["max"] for r in t], "s--", label="great circle, max (start from rest)")
    quad = [r for r in data["speed_games"] if r["dynamics"] == "quadrotor"]
    ax2.plot(
        [r["speed"] for r in quad],
        [r["mean_tracking_error"] for r in quad],
        "^-",
        label="game, mean",
    )
    ax2.plot(
        [r["speed"] for r in quad], [r["max_tracking_error"] for r in quad], "v:", label="game, max"
    )
    ax2.set_yscale("log")
    ax2.set_xlabel("v_D (m/s)")
    ax2.set_ylabel("tracking error (m)")
    ax2.set_title("Tracking error (Crazyflie, R = 1 m)", fontsize=10)
    ax2.legend(fontsize=7)
    ax2.grid(alpha=0.3)

    point = [r for r in data["speed_games"] if r["dynamics"] == "point"]
    ax3.plot([r["speed"] for r in point], [r["captures"] for r in point], "o-", label="point")
    ax3.plot([r["speed"] for r in quad], [r["captures"] for r in quad], "s-", label="quadrotor")
    eps = data["config"]["game_speed_radius"]
    ax3.set_xlabel("v_D = v_A (m/s)")
    ax3.set_ylabel(f"captures ({data['config']['trials']} games of 10 vs 10)")
    ax3.set_title(f"Expert, N = 10, eps = {eps} m", fontsize=10)
    ax3.set_ylim(0, 1.1 * max([r["captures"] for r in data["speed_games"]], default=1))
    ax3.legend(fontsize=8)
    ax3.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def save_figure(fig: Figure, path: str | Path) -> None:
    fig.savefig(str(path), dpi=110)


def quick_config() -> RobotStudyConfig:
    """A small study for tests and a first look."""
    return RobotStudyConfig(
        policies=("expert",),
        sizes=(4,),
        capture_radii=(0.1, 0.2),
        trials=2,
        speeds=(1.0,),
        game_speeds=(1.0,),
    )

"""Quadrotor defenders: RotorPy vehicles tracking the game's plan under the SE(3) controller.

The paper's control module (section 4.3, Figure 2): the defender strategy gives position
commands toward the breaching points and a geometric controller (Mellinger and Kumar 2011)
turns them into thrust and moments. Here each defender is a quadrotor with RotorPy's
``Multirotor`` dynamics (rigid body, first-order motors clipped to their speed range, rotor drag)
under RotorPy's ``SE3Control``, with the physical parameters of RotorPy's vehicle files
(default: the Crazyflie 2.0).

**Reference.** The game keeps its planned defender points (azimuth, elevation), moved at ``v_D``
along the great circle toward the breaching point exactly as in the point game; policies,
payoffs and intruders see that plan. Each game step turns the planned motion into a reference
on the dome surface: the position interpolated along the step, the velocity of the step, the
great circle's centripetal acceleration ``-|w|^2 x / R^2`` and yaw 0, where ``w`` is the plan's
velocity averaged over ``smoothing`` seconds (an exponential average). Along a great circle
``|w| = v_D``; when the plan chatters around a moving breaching point (the point defender then
zig-zags ``v_D dt`` sideways every step while it barely moves), ``|w|`` is small and the
vehicle is not pulled into the dome by a centripetal term the plan does not follow. The
controller runs ``substeps`` times per game step (500 Hz at ``dt = 0.01``) on the vehicle's
true state.

**Engines.** ``batched`` (default) integrates every vehicle at once with the same equations as
``Multirotor._s_dot_fn`` and the same control law as ``SE3Control.update`` (classic RK4 with the
commanded motor speeds held over each substep, as RotorPy holds them over ``solve_ivp``);
``rotorpy`` steps one RotorPy ``Multirotor`` and ``SE3Control`` per vehicle, the slow reference
the batched engine is tested against.

**What is measured.** The capture test uses the vehicles' true positions; the tracking error is
the distance between a vehicle and its reference at the end of every step; a vehicle that is
more than ``dome_margin`` inside the dome (``|x| < R - margin``) commits a dome violation.

RotorPy is imported lazily: the point game needs none of it.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from perimeter_defense.errors import PerimeterDefenseError, check_positive
from perimeter_defense.sim.geometry import dome_to_cartesian

#: How defenders move: ideal points on the dome, or quadrotors tracking them.
DEFENDER_DYNAMICS = ("point", "quadrotor")
#: RotorPy parameter files by vehicle name.
VEHICLES = {"crazyflie": "crazyflie_params", "hummingbird": "hummingbird_params"}
ENGINES = ("batched", "rotorpy")
GRAVITY = 9.81
#: ``SE3Control``'s position gains (its ``__init__``; attitude gains come from the vehicle file).
KP_POS = np.array([6.5, 6.5, 15.0])
KD_POS = np.array([4.0, 4.0, 9.0])

_MISSING = "quadrotor defenders need RotorPy: pip install 'perimeter-defense[robot]'"


def _import(module: str) -> Any:
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise PerimeterDefenseError(_MISSING) from exc


@dataclass(frozen=True)
class QuadrotorConfig:
    """The vehicles, their control rate and what counts as a dome violation."""

    vehicle: str = "crazyflie"
    """RotorPy parameter file: crazyflie (0.03 kg, 92 mm) or hummingbird (0.5 kg)."""
    substeps: int = 5
    """Controller and integration steps per game step (5: 500 Hz at dt = 0.01)."""
    dome_margin: float = 0.05
    """A vehicle more than this inside the dome surface commits a dome violation (m)."""
    aero: bool = True
    """RotorPy's aerodynamic wrenches (parasitic and rotor drag, flapping, lift)."""
    engine: str = "batched"
    """batched (all vehicles at once) or rotorpy (one RotorPy Multirotor per vehicle)."""
    smoothing: float = 0.05
    """Time constant of the plan velocity average behind the centripetal feed-forward (s)."""

    def __post_init__(self) -> None:
        if self.vehicle not in VEHICLES:
            raise PerimeterDefenseError(
                f"unknown vehicle {self.vehicle!r}; choose one of {', '.join(VEHICLES)}"
            )
        if self.engine not in ENGINES:
            raise PerimeterDefenseError(
                f"unknown engine {self.engine!r}; choose one of {', '.join(ENGINES)}"
            )
        if not isinstance(self.substeps, int) or self.substeps < 1:
            raise PerimeterDefenseError(f"substeps must be an integer >= 1; got {self.substeps!r}")
        check_positive("dome_margin", self.dome_margin)
        check_positive("smoothing", self.smoothing)


def vehicle_params(vehicle: str = "crazyflie") -> dict[str, Any]:
    """RotorPy's parameter dictionary of ``vehicle``."""
    if vehicle not in VEHICLES:
        raise PerimeterDefenseError(
            f"unknown vehicle {vehicle!r}; choose one of {', '.join(VEHICLES)}"
        )
    module = _import(f"rotorpy.vehicles.{VEHICLES[vehicle]}")
    return dict(module.quad_params)


class VehicleModel:
    """Arrays of one vehicle type, as ``Multirotor`` and ``SE3Control`` derive them."""

    def __init__(self, params: dict[str, Any], aero: bool = True) -> None:
        p = params
        self.params = p
        self.mass = float(p["mass"])
        self.inertia = np.array(
            [
                [p["Ixx"], p["Ixy"], p["Ixz"]],
                [p["Ixy"], p["Iyy"], p["Iyz"]],
                [p["Ixz"], p["Iyz"], p["Izz"]],
            ],
            dtype=float,
        )
        self.inv_inertia = np.linalg.inv(self.inertia)
        self.rotors = np.array([p["rotor_pos"][k] for k in p["rotor_pos"]], dtype=float)  # (4, 3)
        self.rotor_dir = np.asarray(p["rotor_directions"], dtype=float)
        self.k_eta, self.k_m = float(p["k_eta"]), float(p["k_m"])
        self.k_d, self.k_z = float(p.get("k_d", 0.0)), float(p.get("k_z", 0.0))
        self.k_h, self.k_flap = float(p.get("k_h", 0.0)), float(p.get("k_flap", 0.0))
        self.drag = np.array([p.get("c_Dx", 0.0), p.get("c_Dy", 0.0), p.get("c_Dz", 0.0)])
        self.tau_m = float(p["tau_m"])
        self.speed_min, self.speed_max = float(p["rotor_speed_min"]), float(p["rotor_speed_max"])
        self.kp_att, self.kd_att = float(p.get("kp_att", 310)), float(p.get("kd_att", 57.0))
        self.aero = aero
        k = self.k_m / self.k_eta
        f_to_tm = np.vstack(
            [
                np.ones(len(self.rotors)),
                np.cross(self.rotors, [0.0, 0.0, 1.0])[:, :2].T,
                k * self.rotor_dir,
            ]
        )
        self.tm_to_f = np.linalg.inv(f_to_tm)
        self.hover_speed = float(np.sqrt(self.mass * GRAVITY / (len(self.rotors) * self.k_eta)))

    @property
    def thrust_to_weight(self) -> float:
        return len(self.rotors) * self.k_eta * self.speed_max**2 / (self.mass * GRAVITY)


def rotation_matrix(q: np.ndarray) -> np.ndarray:
    """``(K, 3, 3)`` rotation of unit quaternions ``(K, 4)`` in RotorPy's ``[i, j, k, w]``."""
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )


def se3_control(
    model: VehicleModel,
    x: np.ndarray,
    v: np.ndarray,
    q: np.ndarray,
    w: np.ndarray,
    ref_x: np.ndarray,
    ref_v: np.ndarray,
    ref_a: np.ndarray,
    yaw: float = 0.0,
) -> np.ndarray:
    """``(K, 4)`` commanded motor speeds of ``SE3Control.update``, for ``K`` vehicles at once."""
    m = model
    f_des = m.mass * (
        -KP_POS * (x - ref_x) - KD_POS * (v - ref_v) + ref_a + np.array([0.0, 0.0, GRAVITY])
    )
    rot = rotation_matrix(q)
    u1 = np.einsum("ki,ki->k", f_des, rot[:, :, 2])
    b3 = f_des / np.linalg.norm(f_des, axis=1, keepdims=True)
    c1 = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    b2 = np.cross(b3, c1)
    b2 /= np.linalg.norm(b2, axis=1, keepdims=True)
    b1 = np.cross(b2, b3)
    r_des = np.stack([b1, b2, b3], axis=-1)
    s_err = 0.5 * (np.einsum("kji,kjl->kil", r_des, rot) - np.einsum("kji,kjl->kil", rot, r_des))
    att_err = np.stack([-s_err[:, 1, 2], s_err[:, 0, 2], -s_err[:, 0, 1]], axis=-1)
    iw = w @ m.inertia.T
    u2 = (-m.kp_att * att_err - m.kd_att * w) @ m.inertia.T + np.cross(w, iw)
    tm = np.concatenate([u1[:, None], u2], axis=1)
    f = tm @ m.tm_to_f.T / m.k_eta
    return np.sign(f) * np.sqrt(np.abs(f))


def state_derivative(model: VehicleModel, s: np.ndarray, cmd: np.ndarray) -> np.ndarray:
    """``(K, 17)`` derivative of ``[x, v, q, w, rotor_speeds]`` (``Multirotor._s_dot_fn``, no
    wind, no ground) under constant commanded motor speeds ``cmd`` ``(K, 4)``."""
    m = model
    v, q, w, omega = s[:, 3:6], s[:, 6:10], s[:, 10:13], s[:, 13:17]
    rot = rotation_matrix(q)
    q0, q1, q2, q3 = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    wx, wy, wz = w[:, 0], w[:, 1], w[:, 2]
    q_dot = 0.5 * np.stack(
        [
            q3 * wx - q2 * wy + q1 * wz,
            q2 * wx + q3 * wy - q0 * wz,
            -q1 * wx + q0 * wy + q3 * wz,
            -q0 * wx - q1 * wy - q2 * wz,
        ],
        axis=-1,
    )
    airspeed = np.einsum("kji,kj->ki", rot, v)  # body frame, no wind
    # local airspeed at each rotor hub: (K, 4, 3)
    local = airspeed[:, None, :] + np.cross(w[:, None, :], m.rotors[None, :, :])
    force = np.zeros(local.shape)  # per rotor, body frame: thrust (+ rotor drag)
    force[..., 2] = m.k_eta * omega**2
    moment = np.zeros(local.shape)
    moment[..., 2] = m.rotor_dir * m.k_m * omega**2
    drag = np.zeros(airspeed.shape)
    if m.aero:
        drag = -np.linalg.norm(airspeed, axis=1, keepdims=True) * m.drag * airspeed
        force += -omega[..., None] * np.array([m.k_d, m.k_d, m.k_z]) * local
        e3 = np.array([0.0, 0.0, 1.0])
        moment += -m.k_flap * omega[..., None] * np.cross(local, e3)
        force[..., 2] += m.k_h * (local[..., 0] ** 2 + local[..., 1] ** 2)
    f_body = force.sum(axis=1) + drag
    m_body = np.cross(m.rotors[None, :, :], force).sum(axis=1) + moment.sum(axis=1)
    v_dot = np.einsum("kij,kj->ki", rot, f_body) / m.mass
    v_dot[:, 2] -= GRAVITY
    iw = w @ m.inertia.T
    w_dot = (m_body - np.cross(w, iw)) @ m.inv_inertia.T
    rotor_accel = (cmd - omega) / m.tau_m
    return np.concatenate([v, v_dot, q_dot, w_dot, rotor_accel], axis=1)


def integrate(model: VehicleModel, s: np.ndarray, cmd: np.ndarray, h: float) -> np.ndarray:
    """One RK4 step of length ``h`` with the commands held; quaternions renormalised and motor
    speeds clipped afterwards, as ``Multirotor.step`` does."""
    cmd = np.clip(cmd, model.speed_min, model.speed_max)
    k1 = state_derivative(model, s, cmd)
    k2 = state_derivative(model, s + 0.5 * h * k1, cmd)
    k3 = state_derivative(model, s + 0.5 * h * k2, cmd)
    k4 = state_derivative(model, s + h * k3, cmd)
    out = s + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    out[:, 6:10] /= np.linalg.norm(out[:, 6:10], axis=1, keepdims=True)
    out[:, 13:17] = np.clip(out[:, 13:17], model.speed_min, model.speed_max)
    return out


def hover_state(model: VehicleModel, positions: np.ndarray) -> np.ndarray:
    """``(K, 17)`` vehicles at rest at ``positions`` ``(K, 3)``, level, motors at hover speed."""
    k = positions.shape[0]
    s = np.zeros((k, 17))
    s[:, 0:3] = positions
    s[:, 9] = 1.0
    s[:, 13:17] = model.hover_speed
    return s


class _RotorPyEngine:
    """One RotorPy ``Multirotor`` and ``SE3Control`` per vehicle: the slow reference."""

    def __init__(self, params: dict[str, Any], aero: bool) -> None:
        multirotor = _import("rotorpy.vehicles.multirotor")
        control = _import("rotorpy.controllers.quadrotor_control")
        self.vehicle = multirotor.Multirotor(params, aero=aero)
        self.controller = control.SE3Control(params)

    def step(self, s: np.ndarray, ref: tuple[np.ndarray, ...], h: float) -> np.ndarray:
        out = s.copy()
        for k in range(s.shape[0]):
            state = {
                "x": s[k, 0:3],
                "v": s[k, 3:6],
                "q": s[k, 6:10],
                "w": s[k, 10:13],
                "wind": np.zeros(3),
                "rotor_speeds": s[k, 13:17],
            }
            flat = {
                "x": ref[0][k],
                "x_dot": ref[1][k],
                "x_ddot": ref[2][k],
                "x_dddot": np.zeros(3),
                "x_ddddot": np.zeros(3),
                "yaw": 0.0,
                "yaw_dot": 0.0,
            }
            control = self.controller.update(0.0, state, flat)
            new = self.vehicle.step(state, control, h)
            out[k] = np.concatenate([new["x"], new["v"], new["q"], new["w"], new["rotor_speeds"]])
        return out


class Vehicles:
    """The quadrotors of a batch of games, one per defender, tracking the planned points.

    Attributes:
        state: ``(B * N, 17)`` ``[x, v, q, w, rotor_speeds]`` (RotorPy's quaternion order).
        max_error, error_sum, error_count: tracking error statistics per game ``(B,)``.
        violated: ``(B, N)`` bool, vehicles that went below the dome by more than the margin.
    """

    def __init__(
        self,
        defenders: np.ndarray,
        radius: float,
        dt: float,
        config: QuadrotorConfig = QuadrotorConfig(),
    ) -> None:
        self.config = config
        self.radius = float(radius)
        self.dt = float(dt)
        self.shape = defenders.shape[:2]
        params = vehicle_params(config.vehicle)
        self.model = VehicleModel(params, aero=config.aero)
        self._engine = _RotorPyEngine(params, config.aero) if config.engine == "rotorpy" else None
        self.state = hover_state(self.model, dome_to_cartesian(defenders, radius).reshape(-1, 3))
        b, n = self.shape
        self.max_error = np.zeros(b)
        self.error_sum = np.zeros(b)
        self.error_count = np.zeros(b, dtype=np.int64)
        self.violated = np.zeros((b, n), dtype=bool)
        self.mean_velocity = np.zeros((b * n, 3))

    @property
    def positions(self) -> np.ndarray:
        """``(B, N, 3)`` true positions."""
        return self.state[:, 0:3].reshape(*self.shape, 3)

    def reset_rows(self, which: np.ndarray, fresh: Vehicles) -> None:
        """Put the vehicles of ``fresh`` (one game per true entry of ``which`` ``(B,)``) in
        those games: their state, plan velocity and tracking statistics."""
        own = np.repeat(which, self.shape[1])  # state rows are vehicles, game after game
        self.state[own] = fresh.state
        self.mean_velocity[own] = fresh.mean_velocity
        for name in ("max_error", "error_sum", "error_count", "violated"):
            getattr(self, name)[which] = getattr(fresh, name)

    def track(self, before: np.ndarray, after: np.ndarray, flying: np.ndarray) -> np.ndarray:
        """Fly one game step following the plan from ``before`` to ``after`` (``(B, N, 2)`` dome
        points); only vehicles where ``flying`` ``(B, N)`` is true move. Returns the ``(B, N)``
        tracking error at the end of the step (0 where not flying)."""
        flat = flying.reshape(-1)
        b, n = self.shape
        errors = np.zeros((b, n))
        if not flat.any():
            return errors
        start = dome_to_cartesian(before, self.radius).reshape(-1, 3)[flat]
        end = dome_to_cartesian(after, self.radius).reshape(-1, 3)[flat]
        ref_v = (end - start) / self.dt
        alpha = min(1.0, self.dt / self.config.smoothing)
        mean_v = self.mean_velocity[flat] + alpha * (ref_v - self.mean_velocity[flat])
        self.mean_velocity[flat] = mean_v
        speed2 = np.sum(mean_v**2, axis=1, keepdims=True)
        s = self.state[flat]
        steps = self.config.substeps
        h = self.dt / steps
        for j in range(steps):
            ref_x = start + (j * h) * ref_v
            ref_a = -speed2 * ref_x / self.radius**2
            if self._engine is not None:
                s = self._engine.step(s, (ref_x, ref_v, ref_a), h)
            else:
                cmd = se3_control(self.model, s[:, 0:3], s[:, 3:6], s[:, 6:10], s[:, 10:13],
                                  ref_x, ref_v, ref_a)  # fmt: skip
                s = integrate(self.model, s, cmd, h)
        self.state[flat] = s
        errors.reshape(-1)[flat] = np.linalg.norm(s[:, 0:3] - end, axis=1)
        inside = np.linalg.norm(s[:, 0:3], axis=1) < self.radius - self.config.dome_margin
        self.violated.reshape(-1)[np.flatnonzero(flat)[inside]] = True
        self.max_error = np.maximum(self.max_error, errors.max(axis=1))
        self.error_sum += errors.sum(axis=1)
        self.error_count += flying.sum(axis=1)
        return errors

    def summary(self) -> dict[str, Any]:
        """Tracking error (m) and dome violations over the batch, JSON-ready."""
        count = int(self.error_count.sum())
        return {
            "max_tracking_error": float(self.max_error.max(initial=0.0)),
            "mean_tracking_error": float(self.error_sum.sum() / count) if count else 0.0,
            "dome_violations": int(self.violated.sum()),
        }


def point_summary() -> dict[str, Any]:
    """The same keys for ideal points, which are always on their plan."""
    return {"max_tracking_error": 0.0, "mean_tracking_error": 0.0, "dome_violations": 0}


def track_great_circle(
    speed: float,
    radius: float = 1.0,
    duration: float | None = None,
    dt: float = 0.01,
    config: QuadrotorConfig = QuadrotorConfig(),
    tilt: float = 0.3,
) -> dict[str, Any]:
    """One vehicle starting at rest on the base circle follows a point that runs at ``speed``
    along a great circle over the dome (its plane tilted by ``tilt`` rad from the vertical), by
    default from base to base (``pi R / speed``). Returns the error at the end of every step
    (m), its maximum, its mean over the second half and its final value."""
    check_positive("speed", speed)
    e1 = np.array([1.0, 0.0, 0.0])
    e2 = np.array([0.0, np.sin(tilt), np.cos(tilt)])
    total = np.pi * radius / speed if duration is None else duration

    def point(t: float) -> np.ndarray:
        a = speed * t / radius
        p = np.cos(a) * e1 + np.sin(a) * e2
        return np.array([[[np.arctan2(p[1], p[0]), np.arcsin(np.clip(p[2], -1.0, 1.0))]]])

    vehicles = Vehicles(point(0.0), radius, dt, config)
    steps = max(int(round(total / dt)), 2)
    flying = np.ones((1, 1), dtype=bool)
    errors = np.array(
        [vehicles.track(point(k * dt), point((k + 1) * dt), flying)[0, 0] for k in range(steps)]
    )
    return {
        "errors": errors,
        "max": float(errors.max()),
        "late_mean": float(errors[steps // 2 :].mean()),
        "final": float(errors[-1]),
        "dome_violations": int(vehicles.violated.sum()),
    }

"""Fuzzed checkpoints and environment arguments (hypothesis): each is taken, and then works,
or refused in one line of the project's error, never a traceback of another type, a hang or
a ``MemoryError``."""

from __future__ import annotations

import contextlib
import io
import signal
import time
import warnings
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from perimeter_defense.errors import PerimeterDefenseError

torch = pytest.importorskip("torch")

from perimeter_defense.learn import checkpoint, coordination  # noqa: E402

SETTINGS = settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
#: seconds one checkpoint may take to load or be refused
LOAD_LIMIT = 2.0
#: seconds one environment may take to be built, reset and stepped (or refused)
ENV_LIMIT = 20


def _one_line(exc: Exception) -> None:
    assert "\n" not in str(exc) and len(str(exc)) < 700, str(exc)


@contextlib.contextmanager
def _time_limit(seconds: float, what: object):
    def on_alarm(signum, frame):
        raise TimeoutError(f"input did not finish within {seconds} s: {what!r}")

    previous = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


# -- checkpoints ----------------------------------------------------------------------------

SIZES = st.sampled_from([0, 1, 2, 3, 7, 48, 4096, 10**6, 2**31, 2**63 - 1, -1, -(2**40)])
CONFIG_VALUES = (
    SIZES
    | st.none()
    | st.booleans()
    | st.sampled_from([1.5, float("nan"), float("inf"), -0.0, 1e300, "x", "", "metres"])
    | st.lists(SIZES, max_size=3)
)
DTYPES = [
    torch.float64, torch.float16, torch.bfloat16, torch.int64, torch.int32, torch.uint8,
    torch.bool, torch.complex64, torch.complex128,
]  # fmt: skip
VALUES = [float("nan"), float("inf"), -float("inf"), 1e300, -1e39, 0.0]


@st.composite
def _tensor_change(draw, keys: list[str]):
    """One change to a state dict: ``(kind, key, argument)``."""
    kind = draw(
        st.sampled_from(["shape", "expand", "expand_same", "dtype", "value", "drop", "extra"])
    )
    key = draw(st.sampled_from(keys))
    if kind == "shape":
        arg = tuple(draw(st.lists(st.integers(0, 9), max_size=4)))
    elif kind == "expand":
        arg = draw(st.sampled_from([2, 1000, 2**20, 2**30, 2**40]))
    elif kind == "dtype":
        arg = draw(st.sampled_from(DTYPES))
    elif kind == "value":
        arg = draw(st.sampled_from(VALUES))
    elif kind == "extra":
        arg = draw(st.sampled_from(["bogus", "", key + ".x"]))
    else:
        arg = None
    return kind, key, arg


def _apply(state: dict, change: tuple) -> dict:
    kind, key, arg = change
    state = dict(state)
    tensor = state[key]
    if tensor.numel() > 10**6 and kind in ("expand_same", "dtype", "value"):
        return state  # after an expansion: a copy would allocate what the file never holds
    if kind == "shape":
        state[key] = torch.zeros(arg)
    elif kind == "expand":
        state[key] = torch.zeros(1).expand(arg)
    elif kind == "expand_same":  # the right shape, but one element of storage
        state[key] = torch.zeros(1).expand(tensor.numel()).view(tensor.shape)
    elif kind == "dtype":
        if arg.is_complex:
            state[key] = (tensor + 1j * torch.ones_like(tensor)).to(arg)
        else:
            state[key] = tensor.to(arg)
    elif kind == "value":
        new = tensor.double().clone()
        new.view(-1)[0] = arg
        state[key] = new
    elif kind == "drop":
        del state[key]
    elif kind == "extra":
        state[arg] = torch.zeros(3)
    return state


def _weights_match(model: torch.nn.Module, state: dict) -> None:
    """The network's weights are the file's, exactly."""
    loaded = model.state_dict()
    assert sorted(loaded) == sorted(state)
    for key, value in state.items():
        mine = loaded[key]
        assert mine.shape == value.shape, key
        assert not value.is_complex(), key
        assert torch.equal(mine.double(), value.double()), key


def _save(path: Path, payload: dict) -> None:
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    path.write_bytes(buffer.getvalue())


def _load_or_refuse(load, path: Path, state: dict):
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            with _time_limit(LOAD_LIMIT * 5, path):
                model, _ = load(path)
        except PerimeterDefenseError as exc:
            _one_line(exc)
            model = None
    assert time.perf_counter() - start < LOAD_LIMIT
    if model is not None:
        _weights_match(model, state)
    return model


def _paper_payload() -> dict:
    from perimeter_defense.learn import training
    from perimeter_defense.learn.features import FeatureConfig, input_dim
    from perimeter_defense.learn.models import ModelConfig, build_model
    from perimeter_defense.sim.perception import PerceptionConfig

    perception, features = PerceptionConfig(), FeatureConfig()
    config = ModelConfig(
        input_dim=input_dim(
            perception.n_intruder_features, perception.n_defender_features, features
        ),
        n_candidates=perception.n_intruder_features,
        mlp_hidden=(8,),
        filter_channels=(8,),
        hops=1,
    )
    torch.manual_seed(0)
    return {
        "format": checkpoint.CHECKPOINT_FORMAT,
        "model_config": config.to_dict(),
        "feature_config": asdict(features),
        "perception": training._perception_dict(perception),
        "state_dict": build_model(config).state_dict(),
    }


def _coord_payload() -> dict:
    torch.manual_seed(0)
    config = coordination.CoordConfig(hidden=8, message=4, rounds=1)
    model = coordination.CoordinationNetwork(config)
    return {
        "format": coordination.CHECKPOINT_FORMAT,
        "config": config.to_dict(),
        "state_dict": model.state_dict(),
        "meta": {},
    }


PAPER = _paper_payload()
COORD = _coord_payload()
PAPER_CONFIG_KEYS = [f"model_config.{k}" for k in PAPER["model_config"]] + [
    f"perception.{k}" for k in PAPER["perception"]
]
COORD_CONFIG_KEYS = [f"config.{k}" for k in COORD["config"]] + ["config.bogus"]


def _fuzzed(payload: dict, changes: list, config: list) -> tuple[dict, dict]:
    state = dict(payload["state_dict"])
    for change in changes:
        if change[1] in state:
            state = _apply(state, change)
    out = {**payload, "state_dict": state}
    for where, value in config:
        part, key = where.split(".")
        out[part] = {**out[part], key: value}
    return out, state


def test_the_unchanged_payloads_load(tmp_path):
    for payload, load in ((PAPER, checkpoint.load_checkpoint), (COORD, coordination.load_coord)):
        path = tmp_path / "x.pt"
        _save(path, payload)
        assert _load_or_refuse(load, path, payload["state_dict"]) is not None


@SETTINGS
@given(
    changes=st.lists(_tensor_change(sorted(PAPER["state_dict"])), max_size=3),
    config=st.lists(st.tuples(st.sampled_from(PAPER_CONFIG_KEYS), CONFIG_VALUES), max_size=2),
)
def test_fuzzed_paper_checkpoints(changes, config, tmp_path):
    payload, state = _fuzzed(PAPER, changes, config)
    path = tmp_path / "paper.pt"
    _save(path, payload)
    _load_or_refuse(checkpoint.load_checkpoint, path, state)


@SETTINGS
@given(
    changes=st.lists(_tensor_change(sorted(COORD["state_dict"])), max_size=3),
    config=st.lists(st.tuples(st.sampled_from(COORD_CONFIG_KEYS), CONFIG_VALUES), max_size=2),
)
def test_fuzzed_coordination_checkpoints(changes, config, tmp_path):
    payload, state = _fuzzed(COORD, changes, config)
    path = tmp_path / "coord.pt"
    _save(path, payload)
    _load_or_refuse(coordination.load_coord, path, state)


# -- environment constructors ---------------------------------------------------------------

ENV_VALUES = st.sampled_from(
    [0, 1, 2, 3, -1, -(10**9), 10**9, 2**63, 10**100, 0.0, 0.5, 2.5, -1.0, 1e-300, 1e308,
     float("nan"), float("inf"), True, False, "", "x", "discrete", "flat", None]
)  # fmt: skip


def _env_options() -> list[str]:
    from perimeter_defense.env.options import OPTIONS

    return [k for k in OPTIONS if k not in ("render_mode",)] + ["num_envs", "seed", "bogus"]


ENV_KEYS = _env_options()
ENV_KWARGS = st.dictionaries(st.sampled_from(ENV_KEYS), ENV_VALUES, max_size=3)


def _small(kwargs: dict, games: bool) -> dict:
    """Small defaults beneath the fuzzed values, so that a game that is taken is quick."""
    base = {"n_defenders": 3, "t_max": 2.0}
    if games:
        base["num_envs"] = 2
    out = {**base, **kwargs}
    if not games:
        out.pop("num_envs", None)
        out.pop("seed", None)
    return out


def _built_or_refused(build, kwargs: dict):
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return build(**kwargs)
    except PerimeterDefenseError as exc:
        _one_line(exc)
        return None


@SETTINGS
@given(kwargs=ENV_KWARGS)
def test_fuzzed_batched_env_arguments(kwargs):
    from perimeter_defense.env import batched_env

    kwargs = _small(kwargs, games=True)
    with _time_limit(ENV_LIMIT, kwargs):
        env = _built_or_refused(batched_env, kwargs)
        if env is None:
            return
        env.reset()
        env.step(env.random_actions(np.random.default_rng(0)))


@SETTINGS
@given(kwargs=ENV_KWARGS)
def test_fuzzed_parallel_env_arguments(kwargs):
    pytest.importorskip("pettingzoo")
    from perimeter_defense.env import parallel_env

    kwargs = _small(kwargs, games=False)
    with _time_limit(ENV_LIMIT, kwargs):
        env = _built_or_refused(parallel_env, kwargs)
        if env is None:
            return
        env.reset(seed=0)
        env.action_space(env.agents[0]).seed(0)
        env.step({a: env.action_space(a).sample() for a in env.agents})


@settings(max_examples=10, deadline=None)
@given(kwargs=ENV_KWARGS)
def test_fuzzed_torchrl_env_arguments(kwargs):
    pytest.importorskip("torchrl")
    from perimeter_defense.env import torchrl_env

    kwargs = _small(kwargs, games=True)
    with _time_limit(ENV_LIMIT, kwargs):
        env = _built_or_refused(torchrl_env, kwargs)
        if env is None:
            return
        td = env.reset()
        env.step(env.rand_action(td))

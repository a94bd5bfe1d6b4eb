"""Checkpoint files: plain dictionaries of tensors and numbers.

They are read back with ``torch.load(weights_only=True)``, so loading one never unpickles
arbitrary objects, and checked against the configuration they carry before any use. A
checkpoint is a zip archive; the sizes its members declare are checked before torch
decompresses or allocates anything (:data:`MAX_CHECKPOINT_MEMBER_BYTES` in all), so a small
file cannot expand into gigabytes; once loaded, no tensor may claim more elements than its
storage holds (:func:`check_tensor_sizes`), and the weights are checked against the shapes
their configuration gives before the network is built (:func:`check_state_tensors`).
"""

from __future__ import annotations

import io
import os
from collections.abc import Callable, Iterator
from pathlib import Path

import torch

from perimeter_defense.errors import PerimeterDefenseError
from perimeter_defense.io import atomic_path
from perimeter_defense.learn.features import FeatureConfig, input_dim
from perimeter_defense.learn.models import DecisionNetwork, ModelConfig, build_model
from perimeter_defense.reading import check_archive, read_input_bytes, shorten
from perimeter_defense.sim.perception import PerceptionConfig

CHECKPOINT_FORMAT = "perimeter-defense-checkpoint/1"
#: Largest checkpoint file read; the shipped ones are a few hundred kilobytes.
MAX_CHECKPOINT_BYTES = 64 << 20
#: Most bytes the members of a checkpoint may hold once decompressed, all together.
MAX_CHECKPOINT_MEMBER_BYTES = 256 << 20
#: Largest pickle of a checkpoint (its ``data.pkl``: the dictionary around the tensors, whose
#: data are members of their own; the shipped ones are 2-8 kB). Its size bounds the objects
#: unpickling can build (an opcode is a byte or more): a few megabytes at most, where 32 MiB of
#: empty-list opcodes would build 2.9 GB of lists before any check could look at them.
MAX_CHECKPOINT_PICKLE_BYTES = 1 << 20


def save_checkpoint(path: Path, payload: dict) -> None:
    """Write ``payload`` to ``path`` atomically."""
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    with atomic_path(path) as tmp:
        tmp.write_bytes(buffer.getvalue())


def read_checkpoint_file(path: Path, expected_format: str) -> dict:
    """The dictionary a checkpoint file holds: a bounded read of a regular file, loaded with
    ``weights_only=True`` and checked to be of ``expected_format``."""
    raw = read_input_bytes(path, "checkpoint", MAX_CHECKPOINT_BYTES)
    # torch.save writes a zip archive; anything else (the legacy format declares its storage
    # sizes in a pickle, beyond any check) is refused
    members = check_archive(raw, "checkpoint", path, MAX_CHECKPOINT_MEMBER_BYTES)
    for info in members:
        if info.filename.endswith(".pkl") and info.file_size > MAX_CHECKPOINT_PICKLE_BYTES:
            raise PerimeterDefenseError(
                f"checkpoint {str(path)!r}: its pickle {info.filename!r} declares"
                f" {info.file_size:,} bytes, over the {MAX_CHECKPOINT_PICKLE_BYTES:,} a"
                " checkpoint's dictionary may take"
            )
    try:
        data = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a damaged file
        raise PerimeterDefenseError(
            f"checkpoint {str(path)!r} is corrupt or not a torch file: {type(exc).__name__}"
        ) from None
    check_tensor_sizes(data, f"checkpoint {str(path)!r}")
    if not isinstance(data, dict) or data.get("format") != expected_format:
        policy = checkpoint_policy(data)
        if policy is not None:
            raise PerimeterDefenseError(
                f"checkpoint {str(path)!r} holds a {policy[0]} network (written by"
                f" perimeter-defense {policy[1]}); the policy {policy[0]} takes it"
            )
        raise PerimeterDefenseError(
            f"{str(path)!r} is not a perimeter-defense checkpoint ({expected_format})"
        )
    return data


def _tensors(data: object) -> Iterator[tuple[str, torch.Tensor]]:
    """Every tensor in the dictionaries and lists of a loaded checkpoint, with its key path
    (walked without recursion: a small pickle can nest lists thousands deep)."""
    stack: list[tuple[str, object]] = [("", data)]
    while stack:
        name, value = stack.pop()
        if isinstance(value, torch.Tensor):
            yield name, value
        elif isinstance(value, dict):
            stack.extend((f"{name}.{key}" if name else str(key), v) for key, v in value.items())
        elif isinstance(value, (list, tuple)):
            stack.extend((f"{name}[{k}]", v) for k, v in enumerate(value))


def check_tensor_sizes(data: object, where: str) -> None:
    """Raise unless every tensor of a loaded checkpoint is a plain CPU tensor whose elements
    its storage holds, and all of them together fit :data:`MAX_CHECKPOINT_MEMBER_BYTES`.

    A tensor saved as ``torch.zeros(1).expand(2**30)`` loads from 4 bytes of storage and reads
    as a billion elements: any scan of it (the finiteness check) or copy (into a network)
    would then allocate gigabytes, so it is refused from its sizes alone.
    """
    total = 0
    for name, tensor in _tensors(data):
        if tensor.layout != torch.strided or tensor.device.type != "cpu":
            raise PerimeterDefenseError(
                f"{where}: tensor {shorten(name)!r} is {tensor.layout} on {tensor.device};"
                " a checkpoint holds dense CPU tensors"
            )
        span = tensor.numel() * tensor.element_size()
        stored = tensor.untyped_storage().nbytes()
        if span > stored:
            raise PerimeterDefenseError(
                f"{where}: tensor {shorten(name)!r} of shape {list(tensor.shape)[:8]} reads"
                f" {span:,} bytes from a storage of {stored:,} (an expanded or overlapping"
                " view); a checkpoint's tensors hold their own elements"
            )
        total += span
        if total > MAX_CHECKPOINT_MEMBER_BYTES:
            raise PerimeterDefenseError(
                f"{where}: its tensors span more than {MAX_CHECKPOINT_MEMBER_BYTES:,} bytes"
                " together (views of one storage count each time)"
            )


def check_state_tensors(
    state: object, where: str, network: Callable[[], torch.nn.Module] | None = None
) -> dict[str, torch.Tensor]:
    """``state`` if it maps names to finite tensors and, given ``network`` (what builds the
    network of the checkpoint's configuration), to exactly the names and shapes of its
    weights; else an error naming the first one that differs.

    ``network`` is called on the meta device, so the shapes are compared before any weight is
    allocated: a configuration asking for a huge network is refused at no cost when its
    weights (bounded by the file) do not fill it.
    """
    if not isinstance(state, dict) or not all(
        isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()
    ):
        raise PerimeterDefenseError(f"{where} must map names to tensors")
    if network is not None:
        with torch.device("meta"):
            built = network().state_dict()
        expected = {k: list(v.shape) for k, v in built.items()}
        missing = [k for k in expected if k not in state]
        extra = [k for k in state if k not in expected]
        if missing or extra:
            which = f"lacks {missing[0]!r}" if missing else f"has no use for {extra[0]!r}"
            raise PerimeterDefenseError(
                f"{where} {shorten(which)} ({len(missing)} missing, {len(extra)} extra weights)"
            )
        for key, shape in expected.items():
            if list(state[key].shape) != shape:
                raise PerimeterDefenseError(
                    f"{where} weight {key!r} has shape {list(state[key].shape)[:8]}; its"
                    f" configuration gives {shape}"
                )
            # a copy into the network casts: complex loses its imaginary part, float64 beyond
            # float32's range becomes inf, int64 rounds; the weights loaded must be the file's
            if state[key].dtype != built[key].dtype:
                raise PerimeterDefenseError(
                    f"{where} weight {key!r} is {state[key].dtype}; its network holds"
                    f" {built[key].dtype}"
                )
    bad = [k for k, v in state.items() if v.is_floating_point() and not torch.isfinite(v).all()]
    if bad:
        raise PerimeterDefenseError(f"weights {', '.join(map(shorten, bad[:3]))} are not finite")
    return state


#: Format of the coordination networks (``gnn``, ``mlp``) of
#: :mod:`~perimeter_defense.learn.coordination`, written by ``perimeter-defense dagger``.
COORDINATION_FORMAT = "perimeter-defense/coordination-v1"


def checkpoint_policy(data: object) -> tuple[str, str] | None:
    """``(policy, command that writes it)`` of a checkpoint's contents, ``None`` if unknown:
    the paper's networks (``gnn-paper``, ``mlp-paper``; ``train``) or the coordination
    networks (``gnn``, ``mlp``; ``dagger``)."""
    if not isinstance(data, dict):
        return None
    if data.get("format") == CHECKPOINT_FORMAT:
        model = data.get("model_config")
        kind = model.get("kind") if isinstance(model, dict) else None
        return (f"{kind}-paper", "train") if kind in ("gnn", "mlp") else None
    if data.get("format") == COORDINATION_FORMAT:
        config = data.get("config")
        messages = config.get("use_messages", True) if isinstance(config, dict) else True
        return ("gnn" if messages else "mlp", "dagger")
    return None


def load_checkpoint(path: str | os.PathLike) -> tuple[DecisionNetwork, dict]:
    """A network and the configuration it was trained with, from a checkpoint file.

    Returns:
        ``(model, meta)``; ``meta`` holds ``model_config``, ``feature_config``, ``perception``,
        ``train_config`` (plain dicts) and the rest of the checkpoint.

    Raises:
        PerimeterDefenseError: the file is missing, corrupt, not a checkpoint of this package,
            or its weights do not fit its configuration.
    """
    path = Path(path)
    data = read_checkpoint_file(path, CHECKPOINT_FORMAT)
    missing = [
        k for k in ("model_config", "feature_config", "perception", "state_dict") if k not in data
    ]
    if missing:
        raise PerimeterDefenseError(f"checkpoint {str(path)!r} lacks {', '.join(missing)}")
    try:
        model_config = ModelConfig.from_dict(data["model_config"])
        features = FeatureConfig(**data["feature_config"])
        perception = PerceptionConfig(**data["perception"])
        check_agreement(model_config, features, perception)
        state = check_state_tensors(
            data["state_dict"], "state_dict", lambda: build_model(model_config)
        )
        model = build_model(model_config)
        model.load_state_dict(state)
    except (KeyError, TypeError, ValueError, RuntimeError, PerimeterDefenseError) as exc:
        reason = " ".join(str(exc).split())
        if len(reason) > 300:
            reason = reason[:300] + " ..."
        raise PerimeterDefenseError(
            f"checkpoint {str(path)!r} does not match its configuration: {reason}"
        ) from None
    model.eval()
    return model, data


def check_agreement(
    model: ModelConfig, features: FeatureConfig, perception: PerceptionConfig
) -> None:
    """Raise unless the network's input and output sizes are those its perception produces."""
    if model.n_candidates != perception.n_intruder_features:
        raise PerimeterDefenseError(
            f"the network scores {model.n_candidates} candidates but its perception keeps "
            f"n_intruder_features={perception.n_intruder_features}"
        )
    want = input_dim(perception.n_intruder_features, perception.n_defender_features, features)
    if model.input_dim != want:
        raise PerimeterDefenseError(
            f"the network takes {model.input_dim} inputs but its perception and features"
            f" give {want}"
        )


def export_checkpoint(source: str | os.PathLike, target: str | os.PathLike) -> None:
    """Write the weights and configuration of ``source`` alone (no optimizer state) to
    ``target``: the small file a package ships."""
    _, data = load_checkpoint(source)
    keep = {
        k: data[k]
        for k in (
            "format",
            "model_config",
            "feature_config",
            "perception",
            "train_config",
            "team_sizes",
            "train_samples",
            "epoch",
        )
        if k in data
    }
    keep["state_dict"] = data["state_dict"]
    keep["val_accuracy"] = data.get("val_accuracy", data.get("best_val_accuracy"))
    keep["data_sha256"] = data.get("data_sha256")
    save_checkpoint(Path(target), keep)

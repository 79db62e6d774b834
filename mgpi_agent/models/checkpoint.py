"""Saving and restoring a network together with its config and trainer state.

A checkpoint is one ``torch.save`` file holding a plain dict::

    {
        "format": "mgpi-checkpoint",
        "format_version": 1,
        "config": ModelConfig.to_dict(),      # plain types
        "state_dict": model.state_dict(),
        "extra": {...},                       # whatever the trainer passes
    }

It is read back with ``torch.load(weights_only=True)``, which never runs
arbitrary pickled code; hence ``extra`` may hold only tensors and plain Python
values (dict, list, tuple, str, int, float, bool, None), which covers
``optimizer.state_dict()``, ``torch.get_rng_state()`` and
``numpy.random.Generator.bit_generator.state``. :func:`save_checkpoint` checks
this before it replaces anything.
"""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Any

import torch
from torch import nn

from mgpi_agent.devices import resolve_device
from mgpi_agent.models.config import ModelConfig
from mgpi_agent.models.networks import build_model
from social_party_env._io import atomic_write

CHECKPOINT_FORMAT = "mgpi-checkpoint"
CHECKPOINT_FORMAT_VERSION = 1


def save_checkpoint(
    path: str | os.PathLike[str],
    model: nn.Module,
    config: ModelConfig,
    extra: dict[str, Any] | None = None,
) -> Path:
    """Write ``model``'s weights, ``config`` and ``extra`` to ``path`` atomically.

    The payload is serialised in memory and read back with ``weights_only=True`` (so
    a checkpoint that could not be loaded is never written), then written with
    :func:`social_party_env._io.atomic_write`: a crash leaves either the old
    checkpoint or the new one, never half a file.

    Raises:
        ValueError: ``extra`` holds something ``torch.load(weights_only=True)``
            refuses (e.g. a numpy array or a custom object).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": CHECKPOINT_FORMAT,
        "format_version": CHECKPOINT_FORMAT_VERSION,
        "config": config.to_dict(),
        "state_dict": model.state_dict(),
        "extra": {} if extra is None else dict(extra),
    }
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    try:
        buffer.seek(0)
        torch.load(buffer, map_location="cpu", weights_only=True)
    except Exception as error:
        raise ValueError(
            f"cannot save checkpoint {path}: its contents would not load with "
            f"weights_only=True; keep `extra` to tensors and plain Python types "
            f"(numpy arrays -> torch.from_numpy or .tolist()): {error}"
        ) from error
    with atomic_write(path) as handle:
        handle.write(buffer.getbuffer())
    return path


#: How a file that ``torch.save`` wrote begins: a zip archive (torch >= 1.6) or a pickle.
_TORCH_FILE_STARTS = (b"PK\x03\x04", b"\x80")


def read_checkpoint(path: str | os.PathLike[str], map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """The checked payload of a checkpoint file (its ``format``, version and entries), not
    yet a model: what :func:`load_checkpoint` builds from, and what a fingerprint reads.

    Raises:
        FileNotFoundError: no file at ``path``.
        ValueError: not a torch file (e.g. a JSON or a script given by mistake), a torch
            file that is corrupt or truncated, or not an MGpi checkpoint of this version.
    """
    path = Path(path)
    if not path.is_file():
        hint = f" (a run folder: its checkpoint is {path / 'checkpoint.pt'})" if path.is_dir() else ""
        raise FileNotFoundError(f"no checkpoint file at {path}{hint}")
    with open(path, "rb") as handle:
        start = handle.read(4)
    if not start.startswith(_TORCH_FILE_STARTS):
        raise ValueError(f"{path} is not a checkpoint: it does not begin as the files of torch.save do. Give "
                         "the checkpoint.pt that mgpi train, dagger or run wrote (e.g. runs/mgpi/checkpoint.pt); "
                         "if one of them wrote this file, it is corrupt: delete it and rerun that command")
    # a device this machine lacks is the caller's mistake, not a corrupt file: say so first
    map_location = resolve_device(map_location) if isinstance(map_location, str | torch.device) else map_location
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as error:
        # torch's own text suggests weights_only=False (running the file's code): not ours to give
        detail = str(error).split("\n", 1)[0] if "weights_only" not in str(error) else type(error).__name__
        raise ValueError(f"checkpoint {path} is corrupt, truncated or not an MGpi checkpoint ({detail}): "
                         "if a command of this package wrote it, delete it and rerun that command") from error
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(
            f"{path} is not an MGpi checkpoint (no format={CHECKPOINT_FORMAT!r} entry)"
        )
    version = payload.get("format_version")
    if version != CHECKPOINT_FORMAT_VERSION:
        raise ValueError(
            f"checkpoint {path} has format version {version!r}; this code reads version "
            f"{CHECKPOINT_FORMAT_VERSION}"
        )
    missing = sorted({"config", "state_dict", "extra"} - set(payload))
    if missing:
        raise ValueError(f"checkpoint {path} lacks the entries {missing}")
    return payload


def load_checkpoint(
    path: str | os.PathLike[str], map_location: str | torch.device = "cpu"
) -> tuple[nn.Module, ModelConfig, dict[str, Any]]:
    """Rebuild the model saved in ``path``.

    Returns:
        ``(model, config, extra)``; the model has the saved weights and is in
        training mode, like a freshly built one.

    Raises:
        FileNotFoundError: no file at ``path``.
        ValueError: the file is corrupt or not an MGpi checkpoint, has another
            format version, or its weights do not match the architecture its
            config states.
    """
    path = Path(path)
    payload = read_checkpoint(path, map_location)
    try:
        config = ModelConfig.from_dict(payload["config"])
    except (TypeError, ValueError) as error:
        raise ValueError(f"checkpoint {path} has an invalid model config: {error}") from error
    model = build_model(config)
    try:
        model.load_state_dict(payload["state_dict"], strict=True)
    except (RuntimeError, TypeError, AttributeError) as error:
        raise ValueError(
            f"checkpoint {path}: its weights do not match the {config.architecture!r} "
            f"architecture its config states: {error}"
        ) from error
    model.to(map_location)
    return model, config, payload["extra"]

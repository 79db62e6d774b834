"""One place that turns a ``--device`` string into a usable :class:`torch.device`.

``torch.device("cdua")`` raises a bare ``RuntimeError`` and ``torch.device("cuda")`` only
fails at the first tensor moved there, after the data is loaded; :func:`resolve_device`
checks the name and the hardware up front and says what would work instead.
"""

from __future__ import annotations

import torch


class DeviceError(ValueError):
    """A device name that is not a torch device, or one this machine does not have."""


def available_devices() -> list[str]:
    """The device names that work on this machine (``auto``, ``cpu``, then accelerators)."""
    names = ["auto", "cpu"]
    if torch.cuda.is_available():
        names += ["cuda"] + [f"cuda:{k}" for k in range(torch.cuda.device_count())]
    if getattr(torch.backends, "mps", None) is not None and torch.backends.mps.is_available():
        names.append("mps")
    return names


def resolve_device(name: str | torch.device) -> torch.device:
    """``auto`` -> ``cuda`` when available, else ``cpu``; any other name checked against this machine.

    Raises:
        DeviceError: ``name`` is not a torch device, or names an accelerator (or an index of
            one) that is not available; the message lists the devices that are.
    """
    if isinstance(name, torch.device):
        text = str(name)
    else:
        text = str(name).strip()
    if text == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    hint = f"available here: {', '.join(available_devices())}"
    try:
        device = torch.device(text)
    except (RuntimeError, ValueError, TypeError) as error:
        raise DeviceError(f"--device {text!r} is not a torch device name ({hint})") from error
    if device.type == "cpu":
        return device
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise DeviceError(
                f"--device {text!r}: this torch build or machine has no CUDA "
                f"(torch {torch.__version__}; {hint})"
            )
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise DeviceError(
                f"--device {text!r}: there are only {torch.cuda.device_count()} CUDA device(s) ({hint})"
            )
        return device
    if device.type == "mps":
        if not (getattr(torch.backends, "mps", None) is not None and torch.backends.mps.is_available()):
            raise DeviceError(f"--device {text!r}: MPS is not available on this machine ({hint})")
        return device
    raise DeviceError(f"--device {text!r}: device type {device.type!r} is not supported here ({hint})")

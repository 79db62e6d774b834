"""One training run over several processes or GPUs with DistributedDataParallel.

Started by ``torchrun``, which sets ``RANK``, ``WORLD_SIZE``, ``LOCAL_RANK`` and the
rendezvous address of every process::

    torchrun --nproc-per-node 2 -m mgpi_agent.cli train --distributed --demos D --out R

The backend is ``nccl`` on CUDA (process ``LOCAL_RANK`` drives GPU ``LOCAL_RANK``) and
``gloo`` on the CPU.

Same metrics as one process with the same global batch: every process draws the
same window order from the run's seeded generator and cuts the same global batches
(:meth:`~mgpi_agent.data.WindowDataset.window_batches`); process ``r`` of ``W``
takes windows ``r, r + W, ...`` of each batch (a deterministic split, in the role of
a ``DistributedSampler``) and weights its summed loss by ``W / N`` with ``N`` the
batch's global sample count, so DDP's mean over processes of the gradients is the
gradient of the global batch's mean loss. Loss, accuracy and mAP of the epoch are
reduced over all processes. Only rank 0 writes the checkpoint, the log and the
result.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING

import torch
import torch.distributed as dist
from torch import nn

if TYPE_CHECKING:
    from mgpi_agent.data import Batch, WindowDataset

TORCHRUN_VARIABLES = ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT")


def is_active() -> bool:
    """This process is one of a distributed run (inside :func:`session`)."""
    return dist.is_available() and dist.is_initialized()


def is_main() -> bool:
    """Rank 0 of a distributed run, or any undistributed process: the one that writes."""
    return not is_active() or dist.get_rank() == 0


def _device(device: str, local_rank: int) -> torch.device:
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    chosen = torch.device(device)
    if chosen.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"--device {device} but CUDA is not available here")
        chosen = torch.device("cuda", local_rank if chosen.index is None else chosen.index)
        torch.cuda.set_device(chosen)
    elif chosen.type != "cpu":
        raise ValueError(f"--distributed runs on cpu or cuda, got --device {device}")
    return chosen


@contextmanager
def session(device: str = "auto") -> Iterator[tuple[torch.device, bool]]:
    """Join the process group torchrun set up; yields ``(this process's device, is rank 0)``.

    Raises:
        ValueError: not started by torchrun, or a device that cannot be used.
    """
    missing = [name for name in TORCHRUN_VARIABLES if name not in os.environ]
    if missing:
        raise ValueError(
            f"--distributed needs the processes torchrun starts (missing {', '.join(missing)}): "
            "torchrun --nproc-per-node N -m mgpi_agent.cli train --distributed ..."
        )
    chosen = _device(device, int(os.environ["LOCAL_RANK"]))
    dist.init_process_group(backend="nccl" if chosen.type == "cuda" else "gloo")
    try:
        yield chosen, dist.get_rank() == 0
    finally:
        dist.destroy_process_group()


def wrap_model(model: nn.Module, device: torch.device) -> nn.Module:
    """``model`` in DistributedDataParallel inside a :func:`session`, else ``model`` itself."""
    if not is_active():
        return model
    device_ids = [device.index] if device.type == "cuda" else None
    return nn.parallel.DistributedDataParallel(model, device_ids=device_ids)


def _reduce_sum(values: list[float], device: torch.device) -> list[float]:
    tensor = torch.tensor(values, dtype=torch.float64, device=device)
    dist.all_reduce(tensor)
    return tensor.tolist()


def train_epoch(
    model: nn.Module,
    optimizer: torch.optim.Optimizer,
    dataset: WindowDataset,
    order: torch.Tensor,
    batch_size: int,
    objective: Callable[[nn.Module, Batch], tuple[torch.Tensor, torch.Tensor, float]],
    before_step: Callable[[int], None] | None = None,
    after_step: Callable[[], None] | None = None,
) -> tuple[float, int, int, list[torch.Tensor], list[torch.Tensor]]:
    """One epoch of this process's share of every global batch of ``order``.

    ``objective(model, batch)`` gives ``(logits, summed loss, normaliser)`` of a share; the
    step minimises the sum over all processes divided by the sum of their normalisers (the
    number of samples, or of their class weights), as one process would.

    ``before_step(i)``, if given, runs before the epoch's i-th optimizer step, and
    ``after_step()`` after every step (the weights' moving average).

    Returns the epoch's totals over ALL processes, as the single-process loop of
    :func:`mgpi_agent.train.train` sums them: ``(sum of per-sample losses, correct,
    samples, probabilities, targets)``.
    """
    rank, world = dist.get_rank(), dist.get_world_size()
    step = dataset.windows_per_batch(batch_size)
    order = order.cpu()
    total_loss, correct, seen = 0.0, 0, 0
    probs, targets = [], []
    for index, start in enumerate(range(0, order.numel(), step)):
        global_windows = order[start : start + step]
        mine, weight = global_windows[rank::world], 1.0
        if mine.numel() == 0:  # fewer windows than processes: join DDP's all-reduce with zero
            mine, weight = global_windows[:1], 0.0
        batch = dataset.window_batch(mine)
        logits, summed, norm = objective(model, batch)
        target = batch.real_target
        global_norm, global_count = _reduce_sum([weight * norm, weight * target.numel()], dataset.device)
        optimizer.zero_grad(set_to_none=True)
        (summed * (weight * world / global_norm)).backward()
        if before_step is not None:  # the step size schedule, by the epoch's step index
            before_step(index)
        optimizer.step()
        if after_step is not None:
            after_step()
        if weight:
            # as one process logs it: the step's mean objective times the step's samples
            total_loss += float(summed.detach()) * global_count / global_norm
            correct += int((logits.detach().argmax(dim=-1) == target).sum())
            seen += target.numel()
            probs.append(torch.softmax(logits.detach(), dim=-1).cpu())
            targets.append(target.cpu())
    total_loss, correct, seen = _reduce_sum([total_loss, correct, seen], dataset.device)
    gathered: list[tuple[torch.Tensor, torch.Tensor] | None] = [None] * world
    dist.all_gather_object(gathered, (torch.cat(probs) if probs else torch.empty(0, dataset.n_actions),
                                      torch.cat(targets) if targets else torch.empty(0, dtype=torch.long)))
    all_probs = [part[0] for part in gathered if part is not None]
    all_targets = [part[1] for part in gathered if part is not None]
    return total_loss, int(correct), int(seen), all_probs, all_targets

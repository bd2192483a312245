"""Distributed training under ``torchrun``: the process group (gloo on CPU, nccl on CUDA) and its
shutdown, each rank's device, DistributedDataParallel wrapping and the global mean of a loss."""

from __future__ import annotations

import os

import torch
import torch.distributed as dist
from torch import nn

from graph_motion_glow_ros.core.config_files import resolve_device


def distributed_rank() -> tuple[int, int]:
    """Initialise the process group when launched by torchrun; returns (rank, world size)."""
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    if world_size <= 1:
        return 0, 1
    if not dist.is_initialized():
        backend = "nccl" if torch.cuda.is_available() else "gloo"
        dist.init_process_group(backend=backend)
    return dist.get_rank(), dist.get_world_size()


def shutdown() -> None:
    """Wait for every rank, then destroy the process group (when there is one): a rank that exits
    with the group's threads still running can abort at exit."""
    if dist.is_initialized():
        dist.barrier()
        dist.destroy_process_group()


def rank_device(name: str, rank: int) -> torch.device:
    """The device ``name`` (auto, cpu, cuda) of this rank: its local CUDA index under torchrun."""
    return resolve_device(name, int(os.environ.get("LOCAL_RANK", rank)))


def check_batch_size(batch_size: int, world_size: int) -> None:
    """DDP averages the ranks' mean losses: the global mean only when every rank has as many
    samples."""
    if batch_size % world_size:
        raise ValueError(f"batch size {batch_size} is not a multiple of the {world_size} ranks")


def wrap(module: nn.Module, device: torch.device, world_size: int) -> nn.Module:
    """``module`` in DistributedDataParallel when there are several ranks, else itself. DDP
    broadcasts rank 0's parameters to every rank here."""
    if world_size <= 1:
        return module
    device_ids = [device.index] if device.type == "cuda" else None
    return nn.parallel.DistributedDataParallel(module, device_ids=device_ids)


def global_mean(value: torch.Tensor, world_size: int) -> float:
    """The mean of a scalar over the ranks (itself in a single process)."""
    if world_size > 1:
        value = value.clone()
        dist.all_reduce(value)
        value /= world_size
    return float(value)

"""Training on several processes (``torchrun``): DistributedDataParallel, gloo on the CPU
and NCCL on GPUs.

torchrun sets ``RANK``, ``WORLD_SIZE`` (and ``LOCAL_RANK``, ``MASTER_ADDR``, ...) in each
process; :func:`from_env` then joins the process group. Each rank computes the gradient
of its own share of a step's images (:func:`rank_slice`) and DDP averages them, so every
rank makes the same update; only rank 0 (:attr:`Dist.main`) writes checkpoints, weights
and the card. Without those variables everything is one process, as before.

Usage (an illustration, not run)::

    torchrun --nproc_per_node 2 -m picker detector train --data DIR --out models/NAME
"""

from __future__ import annotations

import hashlib
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import distributed as tdist
from torch import nn

from picker.detection.card import read_card, write_card


@dataclass(frozen=True)
class Dist:
    """This process's place in the run: rank ``rank`` of ``world`` processes."""

    rank: int = 0
    world: int = 1
    local_rank: int = 0
    backend: str | None = None

    @property
    def main(self) -> bool:
        """The one process that writes files."""
        return self.rank == 0

    @property
    def active(self) -> bool:
        return self.world > 1


def from_env(want_cuda: bool | None = None) -> Dist:
    """The run's processes from torchrun's variables, the group joined (once).

    Args:
        want_cuda: NCCL on the local GPU when True, gloo when False; None: CUDA when
            present.
    """
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if "RANK" not in os.environ or world <= 1:
        return Dist()
    cuda = torch.cuda.is_available() if want_cuda is None else want_cuda
    backend = "nccl" if cuda else "gloo"
    local = int(os.environ.get("LOCAL_RANK", "0"))
    if not tdist.is_initialized():
        if cuda:
            torch.cuda.set_device(local)
        tdist.init_process_group(backend=backend)
    # joined already (an earlier stage): the group's backend decides where models go
    return Dist(tdist.get_rank(), tdist.get_world_size(), local, str(tdist.get_backend()))


def device_for(d: Dist, device: str | None) -> torch.device:
    """The device of this rank: its own GPU (``LOCAL_RANK``) under NCCL."""
    dev = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
    if dev.type == "cuda" and d.active:
        return torch.device("cuda", d.local_rank)
    return dev


def wrap(model: nn.Module, d: Dist, device: torch.device) -> nn.Module:
    """``model`` in DistributedDataParallel when the run has several processes."""
    if not d.active:
        return model
    # MobileNet's depthwise kernels (C x 1 x k x k) get gradients whose stride over the
    # size-1 dimension differs from the bucket's: the same memory layout, a false alarm
    warnings.filterwarnings("ignore", message="Grad strides do not match bucket view strides")
    ids = [device.index] if device.type == "cuda" else None
    return nn.parallel.DistributedDataParallel(model, device_ids=ids)


def rank_slice(batch: list, d: Dist) -> list:
    """This rank's share of a step's global batch (every rank the same size)."""
    n = len(batch) // d.world
    return batch[d.rank * n : (d.rank + 1) * n]


def sync_buffers(model: nn.Module, d: Dist) -> None:
    """Rank 0's buffers (BatchNorm statistics) on every rank: each rank's last forward
    pass moved its own."""
    if d.active:
        for b in model.buffers():
            tdist.broadcast(b.data, 0)


def barrier(d: Dist) -> None:
    """Wait for every rank (e.g. until rank 0 has written a stage's output)."""
    if d.active:
        tdist.barrier()


def state_digest(model: nn.Module) -> str:
    """SHA-256 of the state dict (names, then raw bytes, in name order): equal digests,
    equal weights."""
    h = hashlib.sha256()
    for k, v in sorted(model.state_dict().items()):
        h.update(k.encode())
        h.update(v.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def digests(model: nn.Module, d: Dist) -> list[str]:
    """Every rank's :func:`state_digest`, in rank order (the card shows they agree)."""
    mine = state_digest(model)
    if not d.active:
        return [mine]
    out: list[str] = [""] * d.world
    tdist.all_gather_object(out, mine)
    return out


def record_ranks(out: Path, d: Dist, ranks: list[str]) -> None:
    """Rank 0 adds the processes and each rank's weights digest to the card in ``out``
    (``training.distributed``)."""
    if not d.main or not (out / "model.json").is_file():
        return
    card = read_card(out)
    card["training"]["distributed"] = {
        "world_size": d.world,
        "backend": d.backend,
        "state_digests": ranks,  # equal: every rank ended with the same weights
    }
    write_card(out, card)

"""Data-parallel training over a group of learner processes: the collective and the minibatch split.

Every member of a learner group holds the whole global batch (gathered once per update) and identical weights.
For each minibatch of ``m`` rows, member ``r`` computes the loss of its share of the rows as ``sum / m``; the
gradients are summed over the group with one all-reduce, so every member takes the same step as one learner
computing ``mean`` over all ``m`` rows. :class:`Solo` is the one-member case and costs nothing.
"""
from __future__ import annotations

import datetime
import os
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Protocol

import numpy as np
import torch
import torch.distributed as dist


class Collective(Protocol):
    """What a data-parallel update needs from the group it runs in."""

    rank: int
    world_size: int

    def all_reduce_sum(self, flat: torch.Tensor) -> None:
        """Sum a flat float tensor over the group, in place."""
        ...

    def all_gather_bytes(self, data: np.ndarray) -> list[np.ndarray]:
        """Every member's uint8 buffer, in rank order."""
        ...


class Solo:
    """A group of one: the reductions are the identity."""

    rank = 0
    world_size = 1

    def all_reduce_sum(self, flat: torch.Tensor) -> None:
        """Nothing to sum with."""

    def all_gather_bytes(self, data: np.ndarray) -> list[np.ndarray]:
        """Only this member's buffer."""
        return [data]


POLL_S = 0.05
"""How long :func:`finish` polls a collective for completion before it blocks in ``wait()``."""


def finish(work: dist.Work, poll_s: float = POLL_S) -> None:
    """Wait for a collective: poll for completion (yielding the CPU between polls) for up to ``poll_s``, then block
    in ``work.wait()``, which raises the collective's error or its timeout. On the 2-core machine measured, a 40 KB
    all-reduce of two processes on loopback, between steps of compute, took 1.3-2.0 ms with a blocking ``wait()`` and
    0.2-0.45 ms polled; an update of a learner group makes about a hundred of them."""
    deadline = time.perf_counter() + poll_s
    while not work.is_completed() and time.perf_counter() < deadline:
        os.sched_yield()
    work.wait()


class GlooGroup:
    """A gloo process group (TCP) of ``world_size`` members, built directly from a rendezvous store, so that a
    process can leave one and join another (and tests can run several members in one process).

    ``address`` is ``host:port`` of the store that member 0 serves; every member calls this with the same address
    and world size and its own rank; it returns once all have joined (or raises after ``timeout_s``). Gloo's TCP
    links are not authenticated: a group binds loopback on one node and the cluster's own addresses on several.
    """

    def __init__(self, address: str, rank: int, world_size: int, timeout_s: float = 60.0) -> None:
        if not 0 <= rank < world_size:
            raise ValueError(f"rank {rank} is outside a group of {world_size}")
        host, _, port = address.rpartition(":")
        timeout = datetime.timedelta(seconds=timeout_s)
        self._store = dist.TCPStore(host, int(port), world_size, rank == 0, timeout=timeout)
        self._pg = dist.ProcessGroupGloo(self._store, rank, world_size, timeout)
        self.rank, self.world_size = rank, world_size

    def all_reduce_sum(self, flat: torch.Tensor) -> None:
        """One gloo all-reduce (SUM), in place."""
        opts = dist.AllreduceOptions()
        opts.reduceOp = dist.ReduceOp.SUM
        staged = flat.cpu()         # a learner on a GPU sums through host memory (gloo's TCP transport)
        finish(self._pg.allreduce([staged], opts))
        if staged is not flat:
            flat.copy_(staged)

    def all_gather_bytes(self, data: np.ndarray) -> list[np.ndarray]:
        """Sizes first, then the buffers padded to the largest."""
        sizes = torch.zeros(self.world_size, dtype=torch.float64)
        sizes[self.rank] = len(data)
        self.all_reduce_sum(sizes)
        counts = [int(n) for n in sizes.tolist()]
        mine = torch.zeros(max(counts), dtype=torch.uint8)
        mine[:len(data)] = torch.from_numpy(np.ascontiguousarray(data, np.uint8))
        parts = [torch.empty(max(counts), dtype=torch.uint8) for _ in range(self.world_size)]
        finish(self._pg.allgather([parts], [mine]))
        return [p[:n].numpy() for p, n in zip(parts, counts)]

    def close(self) -> None:
        """Leave the group."""
        self._pg = None
        self._store = None


def my_rows(m: int, collective: Collective) -> slice:
    """The contiguous share of a minibatch of ``m`` rows that this member computes."""
    r, w = collective.rank, collective.world_size
    return slice(r * m // w, (r + 1) * m // w)


def gather_rows(fn: Callable[[slice], np.ndarray], n: int, collective: Collective) -> np.ndarray:
    """A whole-batch pass split over the group: ``fn(rows)`` computes a float32 ``(len(rows), ...)`` result for this
    member's share of ``n`` rows (:func:`my_rows`); every member gets all shares concatenated in rank order, the
    ``(n, ...)`` array one member would compute with ``fn(slice(0, n))``."""
    mine = np.ascontiguousarray(fn(my_rows(n, collective)), np.float32)
    if collective.world_size == 1:
        return mine
    parts = collective.all_gather_bytes(mine.reshape(-1).view(np.uint8))
    return np.concatenate([np.frombuffer(p, np.float32) for p in parts]).reshape(n, *mine.shape[1:])


def share_mean(values: torch.Tensor, m: int) -> torch.Tensor:
    """This member's part of a mean over ``m`` rows: ``sum(values) / m`` (the group's parts add up to the mean)."""
    return values.sum() / m


def reduce_gradients(params: Sequence[torch.nn.Parameter], collective: Collective,
                     extras: Iterable[float] = ()) -> list[float]:
    """Sum every parameter's gradient over the group in place (a missing gradient counts as zero), together with
    ``extras`` (scalars such as this member's share of a loss); returns the summed extras."""
    extras = [float(e.detach()) if isinstance(e, torch.Tensor) else float(e) for e in extras]
    if collective.world_size == 1:
        return extras
    grads = [p.grad if p.grad is not None else torch.zeros_like(p) for p in params]
    scalars = torch.tensor(extras, dtype=grads[0].dtype, device=grads[0].device)
    flat = torch.cat([g.reshape(-1) for g in grads] + [scalars])
    collective.all_reduce_sum(flat)
    offset = 0
    for p, g in zip(params, grads):
        n = g.numel()
        p.grad = flat[offset:offset + n].view_as(p).clone()
        offset += n
    return flat[offset:].tolist()


def reduce_scalars(values: Iterable[float], collective: Collective) -> list[float]:
    """Sum a few float64 scalars over the group."""
    values = [float(v.detach()) if isinstance(v, torch.Tensor) else float(v) for v in values]
    if collective.world_size == 1:
        return values
    t = torch.tensor(values, dtype=torch.float64)
    collective.all_reduce_sum(t)
    return t.tolist()

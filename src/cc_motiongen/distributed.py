"""Training on several processes: PyTorch DDP launched by ``torchrun`` (docs/distributed.md).

``torchrun`` starts one process per GPU (or per CPU slot) and sets ``RANK``, ``WORLD_SIZE``,
``LOCAL_RANK``, ``MASTER_ADDR`` and ``MASTER_PORT``; :func:`distributed` reads them, initialises
the process group (NCCL on CUDA, gloo on CPU, ``distributed.timeout_s`` as the collective
timeout) and yields a :class:`DistContext`. Without those variables, or with a world of one, the
context is the single process and nothing is initialised: the same command runs either way. No
process is started or watched here; that is torchrun's elastic agent's job (it stops the whole
job when a worker exits non-zero).

What the trainer needs from the group is small and written down here: the DDP wrapper, the
global batch split into equal local batches, one sum over ranks per optimizer step (loss,
samples, dropped conditions and the preemption flag, so every rank stops at the same step), a
byte broadcast (rank 0's checkpoint and normaliser, so every rank starts from the same state
without a shared file system), a barrier, and a final check that every rank holds rank 0's
parameters. Only rank 0 logs and writes. A failed collective (a rank died, or hung longer than
the timeout) becomes a :class:`~cc_motiongen.errors.DistributedError` naming this rank.

Once one worker fails, torchrun sends SIGTERM to the others. A survivor that noticed the
failure itself may be between the training loop (whose SIGTERM handler asks for a checkpoint)
and its error message when the signal comes; so for the whole job a SIGTERM outside the loop
first writes one line saying which rank it ended and why, then ends the process as SIGTERM does
(status -15): every rank says why it stopped.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import threading
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import timedelta
from typing import Any

import torch
import torch.distributed as dist

from cc_motiongen.config import DistributedConfig
from cc_motiongen.errors import ConfigError, DistributedError

log = logging.getLogger(__name__)

TORCHRUN_ENV = ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT")
HEADER_BYTES = 8  # length prefix of the JSON header of a packed file set
# Words of the messages torch raises when a collective fails (gloo raises a bare RuntimeError).
COLLECTIVE_FAILURE_WORDS = ("gloo", "NCCL", "ProcessGroup", "Connection reset", "Connection closed")


@dataclass(frozen=True)
class DistContext:
    """This process's place in the job; the default is the single process."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))
    backend: str | None = None  # None: no process group
    timeout_s: float = 0.0

    @property
    def enabled(self) -> bool:
        return self.backend is not None

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def comm_device(self) -> torch.device:
        """Where collective buffers live: the GPU for NCCL, the CPU for gloo."""
        return self.device if self.backend == "nccl" else torch.device("cpu")

    def local_batch(self, batch_size: int) -> int:
        """This rank's share of the global batch ``training.batch_size``."""
        if batch_size % self.world_size:
            raise ConfigError(
                "training.batch_size is the global batch and must split evenly over the ranks "
                f"(each of the {self.world_size} ranks takes batch_size / {self.world_size})",
                key="training.batch_size",
                expected=f"a multiple of {self.world_size}",
                found=batch_size,
            )
        return batch_size // self.world_size

    def wrap(self, module: torch.nn.Module, *, find_unused: bool) -> torch.nn.Module:
        """``module`` in DistributedDataParallel (gradients averaged over ranks), or itself."""
        if not self.enabled:
            return module
        from torch.nn.parallel import DistributedDataParallel

        ids = [self.device.index] if self.device.type == "cuda" else None
        return DistributedDataParallel(module, device_ids=ids, find_unused_parameters=find_unused)

    def sum(self, values: torch.Tensor) -> torch.Tensor:
        """Element-wise sum over ranks (a new tensor on ``values``' device)."""
        if not self.enabled:
            return values
        total = values.detach().to(self.comm_device, copy=True)
        dist.all_reduce(total, op=dist.ReduceOp.SUM)
        return total.to(values.device)

    def barrier(self) -> None:
        if self.enabled:
            dist.barrier()

    def broadcast_bytes(self, payload: bytes | None) -> bytes | None:
        """Rank 0's ``payload`` (or its None) on every rank."""
        if not self.enabled:
            return payload
        size = -1 if payload is None else len(payload)
        header = torch.tensor([size if self.is_main else 0], dtype=torch.int64)
        header = header.to(self.comm_device)
        dist.broadcast(header, src=0)
        size = int(header.item())
        if size <= 0:
            return None if size < 0 else b""
        if self.is_main:
            assert payload is not None
            buffer = torch.frombuffer(bytearray(payload), dtype=torch.uint8).to(self.comm_device)
        else:
            buffer = torch.empty(size, dtype=torch.uint8, device=self.comm_device)
        dist.broadcast(buffer, src=0)
        return payload if self.is_main else buffer.cpu().numpy().tobytes()

    def broadcast_files(self, files: Mapping[str, bytes] | None) -> dict[str, bytes] | None:
        """Rank 0's set of files (``name -> bytes``) on every rank."""
        if not self.enabled:
            return None if files is None else dict(files)
        packed = self.broadcast_bytes(None if files is None else pack_files(files))
        return None if packed is None else unpack_files(packed)

    def broadcast_json(self, doc: dict | None) -> dict | None:
        """Rank 0's JSON document on every rank."""
        data = None if doc is None else json.dumps(doc, allow_nan=False).encode("utf-8")
        received = self.broadcast_bytes(data) if self.enabled else data
        return None if received is None else json.loads(received.decode("utf-8"))

    def check_in_sync(self, module: torch.nn.Module) -> None:
        """Raise on every rank unless every rank holds exactly rank 0's parameters."""
        if not self.enabled:
            return
        mine = torch.nn.utils.parameters_to_vector(module.parameters()).detach()
        reference = mine.clone().to(self.comm_device)
        dist.broadcast(reference, src=0)
        differ = (reference.to(mine.device) != mine).sum().to(torch.float64).reshape(1)
        worst = self.sum(differ)
        if float(worst.item()) > 0:
            raise DistributedError(
                "ranks hold different parameters at the end of training (DDP should keep them "
                "identical; a rank-specific code path or non-deterministic op is the likely cause)",
                expected="0 differing values",
                found=f"{int(worst.item())} values differ from rank 0",
            )


def torchrun_world(environ: Mapping[str, str] | None = None) -> tuple[int, int, int] | None:
    """``(rank, world_size, local_rank)`` from the variables torchrun sets, else None."""
    env = os.environ if environ is None else environ
    if not all(env.get(name) for name in TORCHRUN_ENV):
        return None
    try:
        rank, world, local = (int(env[name]) for name in ("RANK", "WORLD_SIZE", "LOCAL_RANK"))
    except ValueError as exc:
        raise DistributedError(f"torchrun variables are not integers: {exc}") from exc
    if not 0 <= rank < world or local < 0:
        raise DistributedError(
            "inconsistent torchrun variables",
            expected="0 <= RANK < WORLD_SIZE",
            found=(rank, world),
        )
    return rank, world, local


def process_device(device: str, local_rank: int) -> torch.device:
    """The device of this rank: ``cuda:LOCAL_RANK`` on CUDA, else the CPU."""
    kind = torch.device(device).type
    if kind == "cuda":
        if not torch.cuda.is_available():
            raise DistributedError("device is cuda but no GPU is visible", key="device")
        return torch.device("cuda", local_rank)
    if kind != "cpu":
        raise DistributedError(
            "distributed training runs on CUDA (NCCL) or the CPU (gloo)",
            key="device",
            expected="cuda or cpu",
            found=device,
        )
    return torch.device("cpu")


def setup(config: DistributedConfig, device: str) -> DistContext:
    """Join the process group when launched by torchrun with several ranks; else single."""
    world = torchrun_world()
    if world is None or world[1] == 1:
        return DistContext(device=torch.device(device))
    rank, size, local = world
    dev = process_device(device, local)
    backend = "nccl" if dev.type == "cuda" else "gloo"
    if dev.type == "cuda":
        torch.cuda.set_device(dev)
    timeout = timedelta(seconds=config.timeout_s)
    # NCCL binds the group to this rank's GPU; gloo needs no device
    dist.init_process_group(backend, timeout=timeout, device_id=dev if backend == "nccl" else None)
    log.info(
        "rank %d of %d (%s, %s), collective timeout %.0f s",
        rank,
        size,
        backend,
        dev,
        timeout.total_seconds(),
    )
    return DistContext(rank, size, local, dev, backend, config.timeout_s)


def teardown(ctx: DistContext) -> None:
    if ctx.enabled and dist.is_initialized():
        dist.destroy_process_group()


def is_collective_failure(exc: BaseException) -> bool:
    """Whether ``exc`` is a failed or timed-out collective (another rank died or hung)."""
    if isinstance(exc, dist.DistError):
        return True
    return isinstance(exc, RuntimeError) and any(w in str(exc) for w in COLLECTIVE_FAILURE_WORDS)


@contextmanager
def distributed(config: DistributedConfig, device: str) -> Iterator[DistContext]:
    """The process group for one run: set up, yielded, torn down; failures become clear errors."""
    ctx = setup(config, device)
    previous = _say_why_on_sigterm(ctx)
    try:
        yield ctx
    except Exception as exc:
        if ctx.enabled and is_collective_failure(exc):
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise DistributedError(
                f"rank {ctx.rank} of {ctx.world_size}: a collective operation failed, so another "
                "rank died or hung (torchrun's failure summary names it); the job stops here "
                f"rather than wait (distributed.timeout_s = {ctx.timeout_s:g} s bounds a "
                f"hung rank). Cause: {first}"
            ) from exc
        raise  # the process exits; the other ranks are stopped by torchrun
    # only here: after a failure the handler stays until the process has said why and exited
    if previous is not None:
        signal.signal(signal.SIGTERM, previous)
    teardown(ctx)


def sigterm_line(ctx: DistContext) -> str:
    """What a rank writes when SIGTERM ends it outside the training loop."""
    return (
        f"error: rank {ctx.rank} of {ctx.world_size}: ended by SIGTERM (torchrun sends it to "
        "every rank once one has failed; its failure summary names that one)\n"
    )


def _say_why_on_sigterm(ctx: DistContext) -> Any:
    """Install the job's SIGTERM handler (main thread, several ranks); return the one it
    replaced (None when nothing was installed)."""
    if not ctx.enabled or threading.current_thread() is not threading.main_thread():
        return None
    line = sigterm_line(ctx).encode()

    def on_sigterm(signum: int, frame: object) -> None:
        os.write(2, line)  # not logging: a handler may interrupt a logging call
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGTERM)

    return signal.signal(signal.SIGTERM, on_sigterm)


def quiet_unless_main(environ: Mapping[str, str] | None = None) -> bool:
    """Whether this process is a rank other than 0 (which logs errors only)."""
    world = torchrun_world(environ)
    return world is not None and world[0] != 0


def pack_files(files: Mapping[str, bytes]) -> bytes:
    """``name -> bytes`` as one byte string: length, JSON header of sizes, the contents."""
    header = json.dumps([[name, len(data)] for name, data in files.items()]).encode("utf-8")
    return len(header).to_bytes(HEADER_BYTES, "little") + header + b"".join(files.values())


def unpack_files(packed: bytes) -> dict[str, bytes]:
    """The inverse of :func:`pack_files`."""
    length = int.from_bytes(packed[:HEADER_BYTES], "little")
    entries = json.loads(packed[HEADER_BYTES : HEADER_BYTES + length].decode("utf-8"))
    files, offset = {}, HEADER_BYTES + length
    for name, size in entries:
        files[name] = packed[offset : offset + size]
        offset += size
    if offset != len(packed):
        raise DistributedError(
            "broadcast file set is truncated", expected=offset, found=len(packed)
        )
    return files

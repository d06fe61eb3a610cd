"""``cc-motiongen generate --audio-dir SOURCE --out OUT``: a catalogue of songs.

Each song's folder ``OUT/<stem>`` is what ``generate --audio SONG --out OUT/<stem>`` writes
(:func:`~cc_motiongen.commands.generation.generate_to_folder`, same model, options and seed),
plus a ``"catalogue"`` record in result.json of the report files; the folder's manifest,
written last, marks it complete with the record (``commands.catalogue_store``). Run again, a
complete song is ``skipped-done``; a partial one is generated again. SOURCE and OUT are local
folders or ``gs://`` prefixes.

**Ranks.** Under ``torchrun`` every rank takes the songs ``i % world_size == rank`` of the list
sorted by file name. A song's result depends on the song, the model and the options alone (the
seed is ``sampling.seed`` for every song, never the rank), so any world size writes the same
folders. Each rank writes its entries to ``OUT/summary-rank<k>.json``; after a barrier rank 0
merges them into ``OUT/summary.json`` (sorted by song) and removes them, then broadcasts the
merged summary so every rank exits with the same status (1 when a song failed, else 0: torchrun
stops the job on the first non-zero exit, so no rank may leave early). The process group is
gloo on the CPU and waits up to :data:`BARRIER_TIMEOUT_S` (or ``distributed.timeout_s`` if
longer) for the slowest rank's share.

``OUT/summary.json`` is ``{"songs": [{"song", "status", "out", "message"}, ...]}`` with
``status`` one of ``ok``, ``failed``, ``skipped-done``; ``song`` is the file name, ``out`` the
song's folder. A song that cannot be generated (a file that is not audio, a silent one) is
``failed`` with the error's message, and the others go on.

**Isolated.** Each song is generated in a child process (``catalogue_worker.SongWorker``), so a
song whose work crashes (a segfault in native code, the out-of-memory killer) is ``failed``
with the signal that ended it, its staging folder ``OUT/.tmp-<stem>`` is removed, and the next
song goes on in a fresh child. **A rerun** skips every complete song and generates again every
other one, the failed ones included (a failure may be the machine's, not the song's; one that
fails again is ``failed`` again, with its new reason).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any, Literal, Protocol

from cc_motiongen.commands.catalogue_store import (
    Destination,
    list_songs,
    local_song,
    seal,
    song_name,
    song_stem,
)
from cc_motiongen.commands.catalogue_worker import SongWork, SongWorker
from cc_motiongen.commands.options import echo as typer_echo
from cc_motiongen.errors import CCMGError, ConfigError

if TYPE_CHECKING:
    from cc_motiongen.checkpoint.exported import LoadedModel
    from cc_motiongen.config import DistributedConfig, Settings
    from cc_motiongen.inference.generation import GenerateOptions

Status = Literal["ok", "failed", "skipped-done"]
SUMMARY_NAME = "summary.json"
RANK_SUMMARY = "summary-rank{rank}.json"
BARRIER_TIMEOUT_S = 24 * 3600.0  # a finished rank waits this long for the slowest rank's share


class Shard(Protocol):
    """This process's place among the ranks (``distributed.DistContext`` is one)."""

    @property
    def rank(self) -> int: ...

    @property
    def world_size(self) -> int: ...

    @property
    def local_rank(self) -> int: ...

    def barrier(self) -> None: ...

    def broadcast_json(self, doc: dict | None) -> dict | None: ...


@dataclass(frozen=True)
class SongOutcome:
    """One entry of summary.json."""

    song: str
    status: Status
    out: str
    message: str


def group_config(settings: Settings) -> DistributedConfig:
    """The catalogue's process group: ``distributed`` with a barrier long enough for a share."""
    timeout = max(settings.distributed.timeout_s, BARRIER_TIMEOUT_S)
    return settings.distributed.model_copy(update={"timeout_s": timeout})


def rank_device(device: str, local_rank: int) -> str:
    """Where a rank samples: ``cuda:LOCAL_RANK`` when ``device`` resolves to an unindexed
    ``cuda`` (one GPU per rank, as torchrun lays them out), else ``device`` resolved."""
    from cc_motiongen.device import resolve_device

    resolved = resolve_device(device)
    if resolved == "cuda":
        return f"cuda:{local_rank}"
    return resolved


def shard_of(songs: Sequence[str], rank: int, world_size: int) -> list[int]:
    """The positions in ``songs`` (sorted) that ``rank`` of ``world_size`` generates."""
    return [i for i in range(len(songs)) if i % world_size == rank]


def check_catalogue_options(features: object, audio: object, edit: object) -> None:
    """``--audio-dir`` replaces ``--audio`` / ``--features`` and has no ``--edit``."""
    given = [
        name
        for name, v in (("--features", features), ("--audio", audio), ("--edit", edit))
        if v is not None
    ]
    if given:
        raise ConfigError(
            "--audio-dir generates a folder of songs; it cannot be combined with "
            + ", ".join(given),
            key="--audio-dir",
        )


def catalogue_command(
    source: str, out: str, settings: Settings, given: tuple[object, ...], options: GenerateOptions
) -> int:
    """``generate --audio-dir``: this rank's songs, the merged summary; the exit status."""
    from cc_motiongen.distributed import distributed
    from cc_motiongen.paths import check_output_place

    check_catalogue_options(*given)
    check_output_place(out)  # before any song
    with distributed(group_config(settings), "cpu") as shard:  # gloo: barriers only
        outcomes = run_catalogue(source, out, settings, shard, options, echo=typer_echo)
    if shard.rank == 0:
        typer_echo(catalogue_message(outcomes, out))
    return exit_status(outcomes)


def run_catalogue(
    source: str,
    out: str,
    settings: Settings,
    shard: Shard,
    options: GenerateOptions,
    *,
    echo: Callable[[str], None] = print,
    work: SongWork | None = None,
) -> list[SongOutcome]:
    """Generate this rank's share of the songs in ``source`` into ``out``; the merged summary
    (every rank's songs) is returned on every rank. ``options`` are every song's (as
    ``generate_to_folder`` takes them). Each song is generated in a child process
    (:class:`SongWorker`: the model loaded once per child, on this rank's device,
    :func:`rank_device`); ``work`` is one song's work in the child (default
    :func:`generate_song_folder`; a module-level function, as ``spawn`` sends it by name)."""
    from cc_motiongen.inference.generation import resolve_model

    resolve_model(options.model)  # a usage error answers before any song
    songs = list_songs(source)
    destination = Destination(out)
    mine = shard_of(songs, shard.rank, shard.world_size)
    device = rank_device(settings.device, shard.local_rank)
    outcomes = []
    with SongWorker(settings, device, options, work or generate_song_folder) as worker:
        for n, i in enumerate(mine, start=1):
            started = time.perf_counter()
            outcome = song_outcome(songs, i, destination, worker)
            outcomes.append(outcome)
            took = time.perf_counter() - started
            tail = f": {outcome.message}" if outcome.status == "failed" else ""
            echo(
                f"[rank {shard.rank}/{shard.world_size}] song {n}/{len(mine)} "
                f"{outcome.song}: {outcome.status} ({took:.1f} s){tail}"
            )
    return merge_summary(destination, shard, outcomes)


def song_outcome(
    songs: Sequence[str], i: int, destination: Destination, worker: SongWorker
) -> SongOutcome:
    """Generate ``songs[i]`` in the worker's child (or skip it when done); a failure, even
    the child's death, becomes a ``failed`` outcome."""
    song, stem = songs[i], song_stem(songs[i])
    name, out = song_name(song), destination.url(stem)
    clash = next((s for s in songs[:i] if song_stem(s) == stem), None)
    if clash is not None:
        message = f"{song_name(clash)} has the same name and writes {out}; rename one of them"
        return SongOutcome(name, "failed", out, message)
    if destination.is_complete(stem):
        return SongOutcome(name, "skipped-done", out, "complete result.json found")
    answer = worker.generate(song, stem, destination)
    return SongOutcome(name, "ok" if answer.status == "ok" else "failed", out, answer.message)


def generate_song_folder(
    song: str,
    stem: str,
    destination: Destination,
    settings: Settings,
    options: GenerateOptions,
    loaded: LoadedModel,
) -> str:
    """One song staged, generated, sealed (result.json last) and committed; its verdict."""
    from cc_motiongen.commands.generation import generate_to_folder

    with local_song(song) as audio, destination.staging(stem) as staging:
        result = generate_to_folder(
            staging, settings, options, audio=audio, loaded=loaded, staged=False
        )
        seal(staging, song_name(song), song)
        destination.commit(staging, stem)
    return result.verdict.message


def merge_summary(
    destination: Destination, shard: Shard, outcomes: list[SongOutcome]
) -> list[SongOutcome]:
    """Every rank's outcomes in ``OUT/summary.json`` (written by rank 0 after a barrier)."""
    merged: dict[str, Any] | None = {"songs": [asdict(o) for o in outcomes]}
    parts = [RANK_SUMMARY.format(rank=rank) for rank in range(shard.world_size)]
    if shard.world_size > 1:
        destination.write(parts[shard.rank], json.dumps(merged, allow_nan=False).encode())
        shard.barrier()  # every rank's part is written
        merged = shard.broadcast_json(_merged(destination, parts) if shard.rank == 0 else None)
    assert merged is not None
    merged["songs"].sort(key=lambda entry: entry["song"])
    if shard.rank == 0:
        text = json.dumps(merged, indent=2, allow_nan=False) + "\n"
        destination.write(SUMMARY_NAME, text.encode("utf-8"))
        for part in parts if shard.world_size > 1 else ():
            destination.remove(part)
    return [SongOutcome(**entry) for entry in merged["songs"]]


def _merged(destination: Destination, parts: list[str]) -> dict[str, list[dict[str, Any]]]:
    """The entries of every rank's part (rank 0, after the barrier)."""
    songs: list[dict[str, Any]] = []
    for part in parts:
        data = destination.read(part)
        if data is None:
            raise CCMGError(
                "a rank's summary is missing after the barrier", file=destination.url(part)
            )
        songs += json.loads(data.decode("utf-8"))["songs"]
    return {"songs": songs}


def exit_status(outcomes: Sequence[SongOutcome]) -> int:
    """1 when a song failed, else 0."""
    return int(any(o.status == "failed" for o in outcomes))


def catalogue_message(outcomes: Sequence[SongOutcome], out: str) -> str:
    """What rank 0 prints at the end: the counts and where the summary is."""
    counts = {s: sum(o.status == s for o in outcomes) for s in ("ok", "skipped-done", "failed")}
    done = ", ".join(f"{n} {s}" for s, n in counts.items())
    return f"{len(outcomes)} songs: {done}; wrote {out.rstrip('/')}/{SUMMARY_NAME}"

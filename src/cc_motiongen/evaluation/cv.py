"""Cross-validation: one model per fold, trained with the trainer, evaluated on its held-out
tracks; resumable fold by fold (docs/evaluation.md).

``OUT/cv/fold-<i>/`` holds ``fold.json`` (the fold's definition, written before training),
``data/`` (the fold's training root: the train tracks' files hard-linked, or copied across file
systems, in the on-disk format), ``run/`` (the trainer's run folder, ``run/model`` its exported
model) and ``evaluation.json`` (the definition and what ``evaluate_fold`` returned, written
last). ``OUT/cv/cv.json`` is the summary :func:`run_cv` returns.

A definition is the fold's train and test tracks, ``k``, ``by``, ``seed`` and a hash of the
settings that shape the model (:func:`config_hash`). A fold whose ``evaluation.json`` holds the
same definition is skipped; one with a finished model is evaluated without training; one with a
checkpoint resumes from it (the trainer's ``resume="auto"``); a recorded definition that differs
is a ConfigError naming the file and the key, never a silent reuse.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Generic, Protocol, TypeVar, cast

from tqdm.auto import tqdm

from cc_motiongen.atomic import write_atomic
from cc_motiongen.checkpoint.exported import MODEL_DIR
from cc_motiongen.checkpoint.folder import KIND_MODEL, json_bytes, parse_json, read_manifest
from cc_motiongen.checkpoint.training import STEP_PREFIX, latest_checkpoint
from cc_motiongen.config import Settings, settings_to_dict
from cc_motiongen.data.loader import PhraseLoader
from cc_motiongen.errors import CCMGError, CheckpointError, ConfigError
from cc_motiongen.evaluation.document import CvSummary, FoldSummary
from cc_motiongen.evaluation.folds import Fold, FoldBy, cv_folds
from cc_motiongen.output.fields import Fields
from cc_motiongen.training.run import PREEMPTED_EXIT, train

log = logging.getLogger(__name__)

CV_DIR = "cv"
CV_FILE = "cv.json"
FOLD_FILE = "fold.json"
EVALUATION_FILE = "evaluation.json"
DATA_DIR = "data"
RUN_DIR = "run"
# Settings that do not change the trained model: where and how verbosely it runs, the cache.
HASH_EXCLUDED = (
    "device",
    "cloud",
    "distributed",
    "run.num_workers",
    "run.log_every",
    "data.cache",
    "data.cache_memory_mb",
    "data.prefetch",
    "data.cache_dir",
)
DEFINITION_KEYS = ("index", "k", "by", "seed", "train_tracks", "test_tracks", "config_hash")


class FoldResult(Protocol):
    """What a fold's evaluation returns: a record written into the fold's evaluation.json."""

    def to_json(self) -> dict[str, object]: ...


R = TypeVar("R", bound=FoldResult)
EvaluateFold = Callable[[Path, Fold], R]  # RUN/model and the fold -> its record
ReadFold = Callable[[Fields], R]  # the record read back from a fold's evaluation.json


@dataclass(frozen=True)
class FoldDefinition:
    """What a fold's records must agree on for its model and evaluation to be reused."""

    index: int
    k: int
    by: str
    seed: int
    train_tracks: tuple[str, ...]
    test_tracks: tuple[str, ...]
    test_styles: tuple[str, ...]
    config_hash: str

    def to_json(self) -> dict[str, object]:
        """The definition as fold.json and a fold's evaluation.json hold it."""
        return {
            "index": self.index,
            "k": self.k,
            "by": self.by,
            "seed": self.seed,
            "train_tracks": list(self.train_tracks),
            "test_tracks": list(self.test_tracks),
            "test_styles": list(self.test_styles),
            "config_hash": self.config_hash,
        }


@dataclass(frozen=True)
class CvRun(Generic[R]):
    """What :func:`run_cv` returns (and ``OUT/cv/cv.json`` holds): the folds and, per fold,
    what ``evaluate_fold`` returned (or its record read back when reused)."""

    summary: CvSummary
    evaluations: tuple[R, ...]

    def to_json(self) -> dict[str, object]:
        doc = self.summary.to_json()
        doc["folds"] = [
            {**fold.to_json(), "evaluation": evaluation.to_json()}
            for fold, evaluation in zip(self.summary.folds, self.evaluations, strict=True)
        ]
        return doc


class FoldPreempted(CCMGError):
    """SIGTERM stopped a fold's training; its checkpoint is kept and the next call resumes."""

    exit_code = PREEMPTED_EXIT


def config_hash(settings: Settings) -> str:
    """SHA-256 of the settings that shape a trained model (all but :data:`HASH_EXCLUDED`)."""
    doc = settings_to_dict(settings)
    for dotted in HASH_EXCLUDED:
        section, _, key = dotted.partition(".")
        if key:
            doc.get(section, {}).pop(key, None)
        else:
            doc.pop(section, None)
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode("utf-8")).hexdigest()


def fold_dir(out: str | Path, index: int) -> Path:
    """``OUT/cv/fold-<index>``."""
    return Path(out) / CV_DIR / f"fold-{index}"


def fold_definition(fold: Fold, *, k: int, by: str, seed: int, digest: str) -> FoldDefinition:
    """What a fold's records must agree on for its model and evaluation to be reused."""
    return FoldDefinition(
        fold.index, k, by, seed, fold.train_tracks, fold.test_tracks, fold.test_styles, digest
    )


def check_definition(recorded: object, definition: FoldDefinition, file: Path) -> None:
    """ConfigError naming the first key where a recorded fold definition (JSON as read)
    differs from ``definition``."""
    if not isinstance(recorded, dict):
        raise ConfigError("no fold definition in the record", file=file, key="fold")
    wanted = definition.to_json()
    for key in DEFINITION_KEYS:
        if recorded.get(key) != wanted[key]:
            raise ConfigError(
                "this cross-validation folder was made with another fold definition (other "
                "tracks, k, seed or settings); choose another --out or remove it",
                file=file,
                key=key,
                expected=_short(wanted[key]),
                found=_short(recorded.get(key)),
            )


def _short(value: object) -> object:
    if isinstance(value, list) and len(value) > 6:
        return f"[{', '.join(map(str, value[:6]))}, ... {len(value)} in all]"
    return value


def corpus_tracks(loader: PhraseLoader) -> tuple[list[str], dict[str, str | None], list[str]]:
    """(tracks with at least one motion phrase, track -> style, tracks without motion)."""
    with_motion = {loader.ref(i).track_id for i in range(len(loader)) if loader.has_motion(i)}
    styles = {track: loader.metadata(track).style for track in loader.track_ids}
    without = [track for track in loader.track_ids if track not in with_motion]
    return sorted(with_motion), styles, without


def build_fold_root(data_root: Path, tracks: tuple[str, ...], dest: Path) -> Path:
    """``dest`` as a data root of ``tracks`` alone: every file of each track folder hard-linked
    (copied where a link is impossible), staged under a temporary name and renamed.

    Not symbolic links: the loader refuses paths that resolve outside its root.
    """
    staging = dest.with_name(f".{dest.name}.partial")
    for stale in (staging, dest):
        if stale.exists():
            shutil.rmtree(stale)  # links only: the corpus keeps its files
    staging.mkdir(parents=True)
    for track in tracks:
        (staging / track).mkdir()
        for src in sorted((data_root / track).iterdir()):
            if src.is_file():
                _link_or_copy(src, staging / track / src.name)
    os.replace(staging, dest)
    return dest


def _link_or_copy(src: Path, dst: Path) -> None:
    try:
        os.link(src, dst)
    except OSError:  # another file system, or links not supported
        shutil.copy2(src, dst)


def finished_model(run_dir: Path) -> int | None:
    """The optimizer step of ``RUN/model`` when a complete exported model is there, else None."""
    try:
        manifest = read_manifest(run_dir / MODEL_DIR, KIND_MODEL)
    except CheckpointError:
        return None
    return int(manifest.get("step", 0))


def checkpoint_step(run_dir: Path) -> int:
    """The step of the run's newest valid checkpoint (0 when there is none)."""
    latest = latest_checkpoint(run_dir)
    return 0 if latest is None else int(latest.name[len(STEP_PREFIX) :])


def _read_record(path: Path) -> dict[str, object] | None:
    return parse_json(path.read_bytes(), path) if path.is_file() else None


def run_cv(
    data_root: str | Path,
    out: str | Path,
    settings: Settings,
    *,
    k: int,
    by: str,
    seed: int,
    evaluate_fold: EvaluateFold[R],
    read_fold: ReadFold[R],
    progress: bool = True,
) -> CvRun[R]:
    """Train and evaluate one model per fold; write ``OUT/cv/cv.json`` and return it.

    ``evaluate_fold(model_dir, fold)`` evaluates ``RUN/model`` on the fold's held-out tracks and
    returns its record; ``read_fold`` reads that record back from a fold's evaluation.json (a
    fold reused). ``OUT/cv/cv.json`` holds ``{"k", "by", "seed", "data",
    "tracks_without_motion", "folds": [{"index", "train_tracks", "test_tracks", "test_styles",
    "status", "start_step", "model_step", "evaluation"}]}`` with status ``trained`` (from step
    0), ``resumed`` (from a checkpoint, or a finished model evaluated) or ``skipped-done``
    (evaluation.json reused).
    """
    root = _local_root(data_root)
    if settings.cloud.gcs_bucket:
        raise ConfigError(
            "cross-validation trains its folds locally; every fold would share one bucket "
            "prefix, so unset cloud.gcs_bucket",
            key="cloud.gcs_bucket",
            found=settings.cloud.gcs_bucket,
        )
    loader = PhraseLoader(root, settings.audio, settings.data, settings.motion)
    tracks, styles, without = corpus_tracks(loader)
    folds = cv_folds(tracks, k, seed, cast(FoldBy, by), styles)  # cv_folds checks `by`
    digest = config_hash(settings)
    entries = []
    for fold in tqdm(folds, desc="cv folds", disable=not progress):
        definition = fold_definition(fold, k=k, by=by, seed=seed, digest=digest)
        entries.append(_run_fold(root, out, settings, fold, definition, evaluate_fold, read_fold))
    summary = CvSummary(k, by, seed, str(data_root), tuple(without), tuple(s for s, _ in entries))
    run = CvRun(summary, tuple(e for _, e in entries))
    write_atomic(Path(out) / CV_DIR / CV_FILE, json_bytes(run.to_json()))
    return run


def _local_root(data_root: str | Path) -> Path:
    text = str(data_root)
    if "://" in text:
        raise ConfigError(
            "cross-validation links the fold's tracks into its folder and needs a local --data "
            "root; copy the corpus locally first (e.g. gsutil -m cp -r)",
            key="--data",
            expected="a local folder",
            found=text,
        )
    return Path(text).resolve()


def _run_fold(
    root: Path,
    out: str | Path,
    settings: Settings,
    fold: Fold,
    definition: FoldDefinition,
    evaluate_fold: EvaluateFold[R],
    read_fold: ReadFold[R],
) -> tuple[FoldSummary, R]:
    """One fold: reuse its evaluation, or train (or resume) it, then evaluate it."""
    folder = fold_dir(out, fold.index)
    fold_file, eval_file = folder / FOLD_FILE, folder / EVALUATION_FILE
    recorded = _read_record(fold_file)
    if recorded is not None:
        check_definition(recorded, definition, fold_file)
    done = _read_record(eval_file)
    if done is not None:
        check_definition(done.get("fold"), definition, eval_file)
        log.info("fold %d: evaluation.json matches; skipped", fold.index)
        stored = Fields(done, eval_file)
        reused = read_fold(stored.node("evaluation"))
        steps = stored.integer("start_step"), stored.integer("model_step")
        return _entry(fold, "skipped-done", *steps), reused
    folder.mkdir(parents=True, exist_ok=True)
    write_atomic(fold_file, json_bytes(definition.to_json()))
    run_dir = folder / RUN_DIR
    start = finished_model(run_dir)
    if start is None:
        start = checkpoint_step(run_dir)
        _train_fold(root, folder, run_dir, settings, fold)
    model_step = finished_model(run_dir)
    if model_step is None:
        raise CheckpointError("training ended without an exported model", file=run_dir)
    evaluation = evaluate_fold(run_dir / MODEL_DIR, fold)
    status = "trained" if start == 0 else "resumed"
    record = {
        "fold": definition.to_json(),
        "status": status,
        "start_step": start,
        "model_step": model_step,
        "evaluation": evaluation.to_json(),
    }
    write_atomic(eval_file, json_bytes(record))
    return _entry(fold, status, start, model_step), evaluation


def _train_fold(root: Path, folder: Path, run_dir: Path, settings: Settings, fold: Fold) -> None:
    """Train the fold's model on its train tracks (resuming a checkpoint when there is one)."""
    data = build_fold_root(root, fold.train_tracks, folder / DATA_DIR)
    log.info("fold %d: training on %d tracks", fold.index, len(fold.train_tracks))
    result = train(str(data), run_dir, settings, resume="auto")
    if result.preempted:
        raise FoldPreempted(
            f"fold {fold.index}: training was stopped by SIGTERM at step {result.step}; run "
            "the same command again to resume it",
            file=result.checkpoint,
        )


def _entry(fold: Fold, status: str, start: int, model_step: int) -> FoldSummary:
    return FoldSummary(
        fold.index, fold.train_tracks, fold.test_tracks, fold.test_styles, status, start, model_step
    )

"""Cross-validation: the folds, and run_cv end to end with the real trainer.

The folds are checked for disjointness, coverage, determinism and their errors. ``run_cv`` trains
two folds of a tiny built-in corpus for a few optimizer steps each; its ``evaluate_fold`` records
what the model was trained on (the fold's data root, and the model's normaliser recomputed from
the train tracks alone) against what it is tested on. Later calls show that a finished fold is
skipped without training (files untouched), that a fold with a model and no evaluation is only
evaluated, that an interrupted fold resumes from its checkpoint (which stays untouched, and the
resumed model is bitwise the uninterrupted one), and that another fold definition is refused.
"""

from __future__ import annotations

import json
import logging
import shutil
from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cc_motiongen.checkpoint.exported import load_model
from cc_motiongen.config import Settings, load_settings
from cc_motiongen.data.dataset import PhraseDataset
from cc_motiongen.data.loader import PhraseLoader
from cc_motiongen.data.normalize import Normalizer
from cc_motiongen.data.synthetic import synth_corpus
from cc_motiongen.errors import ConfigError
from cc_motiongen.evaluation.cv import CvRun, fold_dir, run_cv
from cc_motiongen.evaluation.folds import Fold, cv_folds
from cc_motiongen.output.fields import Fields
from tiny_model import TINY_UNET

TRACKS = [f"t{i:02d}" for i in range(7)]
STYLES = {"t00": "a", "t01": "b", "t02": "a", "t03": "c", "t04": "b", "t05": "d", "t06": "a"}
MAX_STEPS = 4
TINY: dict[str, Any] = {
    "device": "cpu",
    "unet": TINY_UNET,
    "diffusion": {"timesteps": 50},
    "data": {"target_frames": 16, "val_fraction": 0.0},
    "sampling": {"steps": 2, "num_candidates": 1},
    "training": {"batch_size": 2, "warmup_steps": 1, "seed": 3},
    "run": {
        "max_steps": MAX_STEPS,
        "checkpoint_every": 2,
        "keep_last": 2,
        "log_every": 100,
        "val_every": 100,
        "sample_every": 100,
    },
}

# ---------------------------------------------------------------- folds


def _check_partition(folds: list[Fold], tracks: list[str]) -> None:
    tested = Counter(t for fold in folds for t in fold.test_tracks)
    assert sorted(tested) == sorted(tracks) and set(tested.values()) == {1}
    for fold in folds:
        assert set(fold.train_tracks) == set(tracks) - set(fold.test_tracks)
        assert list(fold.train_tracks) == sorted(fold.train_tracks)


def test_track_folds_are_disjoint_cover_every_track_once_and_balance() -> None:
    folds = cv_folds(TRACKS, 3, seed=0)
    _check_partition(folds, TRACKS)
    assert [f.index for f in folds] == [0, 1, 2]
    assert sorted(len(f.test_tracks) for f in folds) == [2, 2, 3]
    assert all(f.test_styles == () for f in folds)  # no styles given


def test_folds_are_a_function_of_the_ids_and_the_seed() -> None:
    folds = cv_folds(TRACKS, 3, seed=7)
    assert cv_folds(list(reversed(TRACKS)), 3, seed=7) == folds  # listing order does not matter
    others = [cv_folds(TRACKS, 3, seed=s) for s in range(1, 6)]
    assert any(o != folds for o in others)  # the seed does choose


def test_style_folds_hold_whole_styles() -> None:
    folds = cv_folds(TRACKS, 3, seed=1, by="style", styles=STYLES)
    _check_partition(folds, TRACKS)
    seen: list[str] = []
    for fold in folds:
        assert fold.test_styles == tuple(sorted({STYLES[t] for t in fold.test_tracks}))
        assert all(STYLES[t] not in fold.test_styles for t in fold.train_tracks)
        seen += fold.test_styles
    assert sorted(seen) == ["a", "b", "c", "d"]  # each style in exactly one test fold
    by_track = cv_folds(TRACKS, 3, seed=1, styles=STYLES)
    assert all(f.test_styles for f in by_track)  # styles are reported in track mode too


@pytest.mark.parametrize(
    ("kwargs", "key", "text"),
    [
        ({"k": 1}, "--cv", "2..7"),
        ({"k": 8}, "--cv", "2..7"),
        ({"k": 5, "by": "style", "styles": STYLES}, "--cv", "2..4"),
        ({"k": 2, "by": "style", "styles": {**STYLES, "t03": None}}, "$.style", "t03"),
        ({"k": 2, "by": "style"}, "$.style", "7 track"),
        ({"k": 2, "by": "genre"}, "--cv-by", "genre"),
    ],
)
def test_bad_fold_requests_are_config_errors(kwargs: dict[str, Any], key: str, text: str) -> None:
    with pytest.raises(ConfigError) as err:
        cv_folds(TRACKS, seed=0, **kwargs)
    assert err.value.key == key and text in str(err.value)


def test_duplicate_track_ids_are_refused() -> None:
    with pytest.raises(ConfigError, match="duplicate"):
        cv_folds(["a", "b", "a"], 2, seed=0)


# ---------------------------------------------------------------- run_cv end to end


@pytest.fixture(scope="module")
def corpus(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Four built-in tracks of 6 s (two or three phrases each)."""
    root = tmp_path_factory.mktemp("cv-corpus")
    s = load_settings()
    synth_corpus(root, s.audio, s.motion, tracks=4, duration=6.0, seed=0, progress=False)
    return root


def _settings(**training: Any) -> Settings:
    return load_settings(**{**TINY, "training": {**TINY["training"], **training}})


@dataclass(frozen=True)
class Seen:
    """What a fold's model was trained on against what it is tested on (the fold's record)."""

    trained_on: tuple[str, ...]
    tested_on: tuple[str, ...]
    leaked: tuple[str, ...]
    normalizer_is_train_tracks: bool
    step: int

    def to_json(self) -> dict[str, object]:
        doc = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in doc.items()}

    @classmethod
    def read(cls, doc: Fields) -> Seen:
        return cls(doc.texts("trained_on"), doc.texts("tested_on"), doc.texts("leaked"),
                   doc.flag("normalizer_is_train_tracks"), doc.integer("step"))  # fmt: skip


class Recorder:
    """evaluate_fold: what the fold's model trained on against what it is tested on."""

    def __init__(self, corpus: Path, settings: Settings, fail_on: int | None = None) -> None:
        self.corpus, self.settings, self.fail_on = corpus, settings, fail_on
        self.calls: list[int] = []

    def __call__(self, model_dir: Path, fold: Fold) -> Seen:
        self.calls.append(fold.index)
        if fold.index == self.fail_on:
            raise RuntimeError("evaluation interrupted")
        s = self.settings
        root = model_dir.parents[1] / "data"  # OUT/cv/fold-<i>/run/model -> OUT/cv/fold-<i>/data
        seen = PhraseLoader(root, s.audio, s.data, s.motion)
        full = PhraseLoader(self.corpus, s.audio, s.data, s.motion)
        train_idx = [i for i, r in enumerate(full.refs) if r.track_id in fold.train_tracks]
        expected = Normalizer.compute(
            PhraseDataset(full, s.data, None, train=True, indices=train_idx)
        )
        model = load_model(model_dir)
        return Seen(
            trained_on=tuple(sorted({r.track_id for r in seen.refs})),
            tested_on=fold.test_tracks,
            leaked=tuple(sorted({r.track_id for r in seen.refs} & set(fold.test_tracks))),
            normalizer_is_train_tracks=bool(
                np.allclose(model.normalizer.motion_mean, expected.motion_mean)
                and np.allclose(model.normalizer.audio_std, expected.audio_std)
            ),
            step=int(model.step),
        )


def _cv(
    corpus: Path, out: Path, settings: Settings, evaluate: Recorder, k: int = 2, seed: int = 0
) -> CvRun[Seen]:
    return run_cv(corpus, out, settings, k=k, by="track", seed=seed, evaluate_fold=evaluate,
                  read_fold=Seen.read, progress=False)  # fmt: skip


def _stamps(out: Path) -> dict[str, tuple[int, int]]:
    """(inode, mtime_ns) of every file of the folds' run folders."""
    return {
        str(p.relative_to(out)): (p.stat().st_ino, p.stat().st_mtime_ns)
        for p in sorted((out / "cv").glob("fold-*/run/**/*"))
        if p.is_file()
    }


@pytest.mark.slow
def test_run_cv_trains_evaluates_skips_and_resumes(
    corpus: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    out, settings = tmp_path / "eval", _settings()
    record = Recorder(corpus, settings)
    first = _cv(corpus, out, settings, record)
    assert [f.status for f in first.summary.folds] == ["trained", "trained"]
    assert [f.start_step for f in first.summary.folds] == [0, 0]
    for entry, ev in zip(first.summary.folds, first.evaluations, strict=True):
        assert ev.trained_on == entry.train_tracks and ev.tested_on == entry.test_tracks
        assert ev.leaked == () and ev.normalizer_is_train_tracks and ev.step == MAX_STEPS
    assert json.loads((out / "cv" / "cv.json").read_text()) == first.to_json()
    stamps = _stamps(out)
    assert any("checkpoints/step-00000002" in name for name in stamps)

    # a second call: both folds skipped, nothing trained, evaluated or rewritten
    again = Recorder(corpus, settings)
    second = _cv(corpus, out, settings, again)
    assert [f.status for f in second.summary.folds] == ["skipped-done", "skipped-done"]
    assert again.calls == [] and _stamps(out) == stamps
    assert second.evaluations == first.evaluations  # read back from the folds' records

    # fold 0 lost its evaluation; fold 1 was interrupted after its step-2 checkpoint
    fold0, fold1 = fold_dir(out, 0), fold_dir(out, 1)
    reference = (fold1 / "run" / "model" / "model.safetensors").read_bytes()
    (fold0 / "evaluation.json").unlink()
    (fold1 / "evaluation.json").unlink()
    shutil.rmtree(fold1 / "run" / "model")
    shutil.rmtree(fold1 / "run" / "checkpoints" / f"step-{MAX_STEPS:08d}")
    kept = {n: v for n, v in _stamps(out).items() if "fold-1" not in n or "step-00000002" in n}
    failing = Recorder(corpus, settings, fail_on=1)  # and the evaluation of fold 1 fails
    with caplog.at_level(logging.INFO), pytest.raises(RuntimeError, match="interrupted"):
        _cv(corpus, out, settings, failing)
    assert failing.calls == [0, 1]
    resumed = [r.getMessage() for r in caplog.records if r.name == "cc_motiongen.training.run"]
    assert len(resumed) == 1 and resumed[0].endswith("at optimizer step 2")  # not from step 0
    now = _stamps(out)
    assert {n: now[n] for n in kept} == kept  # fold 0 not retrained; fold 1's step 2 untouched
    assert (fold1 / "run" / "model" / "model.safetensors").read_bytes() == reference  # exact

    # the next call evaluates fold 1's finished model without training it
    last = Recorder(corpus, settings)
    third = _cv(corpus, out, settings, last)
    assert last.calls == [1] and _stamps(out) == now
    assert [f.status for f in third.summary.folds] == ["skipped-done", "resumed"]
    assert third.evaluations[1] == first.evaluations[1]
    record1 = json.loads((fold1 / "evaluation.json").read_text())
    assert record1["start_step"] == MAX_STEPS and record1["fold"]["test_tracks"] == list(
        first.summary.folds[1].test_tracks
    )
    fold0_record = json.loads((fold0 / "evaluation.json").read_text())
    assert fold0_record["status"] == "resumed" and fold0_record["start_step"] == MAX_STEPS

    # another definition of the folds is refused, not silently reused
    for kwargs, key in (({"seed": 1}, "seed"), ({"k": 3}, "k")):
        with pytest.raises(ConfigError) as err:
            _cv(corpus, out, settings, last, **kwargs)
        assert err.value.key == key
    with pytest.raises(ConfigError) as err:
        _cv(corpus, out, _settings(lr=1e-3), last)
    assert err.value.key == "config_hash"


def test_run_cv_refuses_before_training(corpus: Path, tmp_path: Path) -> None:
    settings, never = _settings(), Recorder(corpus, _settings())
    styles = {_style_of(corpus / t) for t in ("synth-0000", "synth-0001", "synth-0002")}
    assert len(styles) == 3  # the corpus has three styles: four style folds cannot exist
    cases: list[tuple[dict[str, Any], Settings, str]] = [
        ({"data_root": corpus, "by": "style", "k": 4}, settings, "--cv"),
        ({"data_root": "gs://bucket/corpus", "by": "track", "k": 2}, settings, "--data"),
        ({"data_root": corpus, "by": "track", "k": 2}, _settings_bucket(), "cloud.gcs_bucket"),
    ]
    for kwargs, s, key in cases:
        with pytest.raises(ConfigError) as err:
            run_cv(out=tmp_path, settings=s, seed=0, evaluate_fold=never, read_fold=Seen.read,
                   progress=False, **kwargs)  # fmt: skip
        assert err.value.key == key
    assert never.calls == [] and not (tmp_path / "cv").exists()


def _style_of(track: Path) -> str:
    return str(json.loads((track / "metadata.json").read_text())["style"])


def _settings_bucket() -> Settings:
    return load_settings(**{**TINY, "cloud": {"gcs_bucket": "some-bucket"}})

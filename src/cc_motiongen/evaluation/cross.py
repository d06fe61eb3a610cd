"""``cc-motiongen evaluate --cv K``: one model per held-out fold, each evaluated on its fold.

:func:`cross_validate` hands :func:`~cc_motiongen.evaluation.cv.run_cv` (training, resume,
``OUT/cv/``) an ``evaluate_fold`` that runs the same evaluation as without ``--cv``, restricted to
the fold's held-out tracks. The document it returns has one set per fold (``fold-<i>``), so
``evaluation.json`` and ``evaluation.html`` read as for one model, plus ``cv`` (the folds and
their status). Each fold's evaluation is read back from what ``run_cv`` recorded
(``evaluation.document``), so a fold reused from an earlier run reads as one just evaluated.
Folds are drawn with ``data.split_seed``.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from cc_motiongen.config import Settings
from cc_motiongen.errors import ConfigError
from cc_motiongen.evaluation.cv import CV_DIR, CV_FILE, run_cv
from cc_motiongen.evaluation.document import CvSummary, EvaluationDoc, FoldSummary, evaluation_from
from cc_motiongen.evaluation.evaluate import EvaluateOptions, run_evaluation
from cc_motiongen.evaluation.folds import Fold
from cc_motiongen.output.fields import Fields


def cross_validate(opts: EvaluateOptions, settings: Settings, *, k: int, by: str) -> EvaluationDoc:
    """Train and evaluate ``k`` fold models on ``opts.data``; the combined document."""
    if opts.data is None:
        raise ConfigError("--cv needs --data ROOT (a corpus with motion)", key="--data")
    if opts.audio_dir is not None:
        raise ConfigError("--cv evaluates held-out tracks of --data only", key="--audio-dir")
    data = opts.data

    def evaluate_fold(model_dir: Path, fold: Fold) -> dict[str, object]:
        fold_opts = replace(
            opts,
            model=model_dir,
            tracks=fold.test_tracks,
            out=opts.out / "cv" / f"fold-{fold.index}",
        )
        return run_evaluation(fold_opts, settings).to_json()

    cv = run_cv(
        data,
        opts.out,
        settings,
        k=k,
        by=by,
        seed=settings.data.split_seed,
        evaluate_fold=evaluate_fold,
        progress=opts.progress,
    )
    where = Path(opts.out) / CV_DIR / CV_FILE
    run = Fields(cv, where)
    folds = run.nodes("folds")
    evaluations = [evaluation_from(f.node("evaluation")) for f in folds]
    summary = CvSummary(
        k=run.integer("k"),
        by=run.text("by"),
        seed=run.integer("seed"),
        data=run.text("data"),
        tracks_without_motion=run.texts("tracks_without_motion"),
        folds=tuple(FoldSummary.read(f) for f in folds),
    )
    sets = {
        f"fold-{f.index}": e.sets["data"] for f, e in zip(summary.folds, evaluations, strict=True)
    }
    model = f"{k} fold models (OUT/cv/fold-*/run/model)"
    return replace(evaluations[0], model=model, sets=sets, cv=summary)

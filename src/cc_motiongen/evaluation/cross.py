"""``cc-motiongen evaluate --cv K``: one model per held-out fold, each evaluated on its fold.

:func:`cross_validate` hands :func:`~cc_motiongen.evaluation.cv.run_cv` (training, resume,
``OUT/cv/``) an ``evaluate_fold`` that runs the same evaluation as without ``--cv``, restricted to
the fold's held-out tracks. The document it returns has one set per fold (``fold-<i>``), so
``evaluation.json`` and ``evaluation.html`` read as for one model, plus ``cv`` (the folds and
their status); a fold reused from an earlier run is read back from its evaluation.json
(``evaluation.document``). Folds are drawn with ``data.split_seed``.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from cc_motiongen.config import Settings
from cc_motiongen.errors import ConfigError
from cc_motiongen.evaluation.cv import run_cv
from cc_motiongen.evaluation.document import EvaluationDoc, evaluation_from
from cc_motiongen.evaluation.evaluate import EvaluateOptions, run_evaluation
from cc_motiongen.evaluation.folds import Fold


def cross_validate(opts: EvaluateOptions, settings: Settings, *, k: int, by: str) -> EvaluationDoc:
    """Train and evaluate ``k`` fold models on ``opts.data``; the combined document."""
    if opts.data is None:
        raise ConfigError("--cv needs --data ROOT (a corpus with motion)", key="--data")
    if opts.audio_dir is not None:
        raise ConfigError("--cv evaluates held-out tracks of --data only", key="--audio-dir")
    data = opts.data

    def evaluate_fold(model_dir: Path, fold: Fold) -> EvaluationDoc:
        fold_opts = replace(
            opts,
            model=model_dir,
            tracks=fold.test_tracks,
            out=opts.out / "cv" / f"fold-{fold.index}",
        )
        return run_evaluation(fold_opts, settings)

    cv = run_cv(
        data,
        opts.out,
        settings,
        k=k,
        by=by,
        seed=settings.data.split_seed,
        evaluate_fold=evaluate_fold,
        read_fold=evaluation_from,
        progress=opts.progress,
    )
    folds = zip(cv.summary.folds, cv.evaluations, strict=True)
    sets = {f"fold-{fold.index}": evaluation.sets["data"] for fold, evaluation in folds}
    model = f"{k} fold models (OUT/cv/fold-*/run/model)"
    return replace(cv.evaluations[0], model=model, sets=sets, cv=cv.summary)

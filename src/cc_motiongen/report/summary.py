"""The report's words: the headline, what refinement did and what it cost, the tables' rows.

Everything here reads the record of a ``result.json`` (``output.record.ResultFile``), so the
picture (report/figure.py) and the page (report/page.py) say the same thing in the same words.
For a song the words come from its ``phrases``: what each drew, what passed before refinement,
which were refined, and how long each took.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from cc_motiongen.output.record import CandidateRecord, PhraseRecord, ResultFile
from cc_motiongen.results import BodyBeat, GenerationMetrics

STATUS_TEXT = {
    "ok": "Selected",
    "no_candidate_passed": "No candidate passed",
    "rescued_by_refinement": "Rescued by refinement",
    "no_steady_beat": "No steady beat",
}
PHRASE_HEADER = (
    "phrase",
    "kind",
    "start s",
    "end s",
    "drawn",
    "passed as drawn",
    "refined",
    "refinement",
    "score",
    "on the beat",
    "refinement s",
    "total s",
)


def fmt(value: float | None) -> str:
    """A score-like number in three decimals, '–' when absent (None, or a non-finite number,
    which strict JSON stores as null)."""
    return "–" if value is None or not math.isfinite(value) else f"{float(value):.3f}"


def seconds(value: float) -> float:
    """A time of the record, 0 where it was not finite (stored as null)."""
    return value if math.isfinite(value) else 0.0


def score_columns(candidates: Sequence[CandidateRecord]) -> tuple[list[str], list[str]]:
    """Names of the checks and of the score components, in the order of the records."""
    check_names = [c.name for c in candidates[0].checks] if candidates else []
    comp_names = next((list(c.score.components) for c in candidates if c.score), [])
    return check_names, comp_names


def headline(result: ResultFile) -> str:
    """One line: the verdict, what was selected, how many passed as drawn, the score, and the
    input's beat confidence when it was measured (:func:`beat_summary`) and whether the decoded
    body is on the beat (:func:`body_beat_summary`)."""
    text = _song_headline(result) if result.phrases else _phrase_headline(result)
    extra = [t for t in (body_beat_summary(result), beat_summary(result)) if t is not None]
    return ". ".join([text, *extra])


def _phrase_headline(result: ResultFile) -> str:
    sel, m = result.selected, result.metrics
    status = STATUS_TEXT.get(result.verdict.status, result.verdict.status)
    verdict = "passes" if sel.passed else "FAILED the sanity checks"
    refined = ", refined" if sel.refined else ""
    return (
        f"{status}: candidate {sel.index} (seed {sel.seed}) {verdict}{refined}; "
        f"{m.raw_passed} of {m.num_samples} candidates passed as drawn; "
        f"score {fmt(m.best_score)}"
    )


def _song_headline(result: ResultFile) -> str:
    phrases, m = result.phrases, result.metrics
    verdict = "passes" if result.selected.passed else "FAILED the sanity checks"
    refined = sum(p.refined for p in phrases)
    return (
        f"Song of {len(phrases)} phrases {verdict}; {m.raw_passed} of {m.num_samples} "
        f"candidates passed as drawn; {refined} of {len(phrases)} phrases refined; "
        f"score {fmt(m.best_score)}"
    )


def _cost(m: GenerationMetrics) -> str:
    return (
        f"{seconds(m.refinement_time_s):.2f} s of "
        f"{seconds(m.total_time_s):.2f} s went to refinement"
    )


def refinement_summary(result: ResultFile) -> str:
    """What refinement did and what it cost, e.g. 'Refinement: 4 of 4 phrases refined; 3.25 s
    of 4.56 s went to refinement'."""
    cost = _cost(result.metrics)
    phrases = result.phrases
    if phrases:
        refined = sum(p.refined for p in phrases)
        text = f"Refinement: {refined} of {len(phrases)} phrases refined; {cost}"
        seams = result.refinement
        if seams is not None:
            kept = "kept" if seams.accepted else "not kept"
            text += f"; the stitched song was refined at its seams ({kept}: {seams.reason})"
        return text
    record = result.refinement
    if record is None:
        return f"Refinement: not attempted; {cost}"
    kept = "kept" if record.accepted else "tried, not kept"
    return f"Refinement: {kept} ({record.reason}); {cost}"


def phrase_rows(result: ResultFile) -> list[list[str]]:
    """One row per phrase of a song, in the columns of :data:`PHRASE_HEADER`."""
    return [_phrase_row(p) for p in result.phrases]


def _phrase_row(phrase: PhraseRecord) -> list[str]:
    m, record = phrase.metrics, phrase.refinement
    if record is not None:
        how = ("kept: " if record.accepted else "not kept: ") + record.reason
    else:
        how = "not attempted"
    if phrase.refined and not (record and record.accepted):
        how += "; refined with the song's seams"
    return [
        str(phrase.index),
        str(phrase.kind),
        f"{phrase.start_time:.2f}",
        f"{phrase.end_time:.2f}",
        str(m.num_samples),
        f"{m.raw_passed} ({m.sanity_pass_rate:.0%})",
        "yes" if phrase.refined else "no",
        how,
        fmt(m.best_score),
        on_the_beat(phrase.body_beat),
        f"{seconds(m.refinement_time_s):.2f}",
        f"{seconds(m.total_time_s):.2f}",
    ]


def on_the_beat(record: BodyBeat | None) -> str:
    """'0.31, chance 0.22': the decoded body's BAS (music to motion) and its chance level."""
    if record is None:
        return "–"
    return f"{record.music_to_motion:.2f}, chance {record.chance:.2f}"


def body_beat_summary(result: ResultFile) -> str | None:
    """Whether the decoded body's speed dips fall on the music's beats, beside the chance level
    (None when result.json has no decoded body)."""
    record = result.body_beat
    if record is None:
        return None
    return (
        f"On the beat: {on_the_beat(record)} (the decoded body's speed dips against the music's "
        f"beats, BAS sigma {record.sigma_s:.2f} s)"
    )


def beat_summary(result: ResultFile) -> str | None:
    """The input's beat confidence in words (None when result.json has none)."""
    beat = result.beat
    if beat is None:
        return None
    figure = f"beat confidence {beat.confidence:.3f} (level {beat.level:.3f})"
    if beat.steady:
        return f"Beat: steady; {figure}"
    unreliable = ", ".join(beat.unreliable)
    return f"Beat: NO steady beat found; {figure}; unreliable: {unreliable}"

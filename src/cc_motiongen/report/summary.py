"""The report's words: the headline, what refinement did and what it cost, the tables' rows.

Everything here reads a ``result.json`` document (``output.folder``), so the picture
(report/figure.py) and the page (report/page.py) say the same thing in the same words. For a
song the words come from its ``phrases``: what each drew, what passed before refinement, which
were refined, and how long each took.
"""

from __future__ import annotations

from typing import Any

from cc_motiongen.results import passed_count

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


def fmt(value: Any) -> str:
    """A score-like number in three decimals, '–' when absent."""
    return "–" if value is None else f"{float(value):.3f}"


def score_columns(candidates: list[dict[str, Any]]) -> tuple[list[str], list[str]]:
    """Names of the checks and of the score components, in the order of the records."""
    check_names = [c["name"] for c in candidates[0]["checks"]] if candidates else []
    comp_names = next((list(c["score"]["components"]) for c in candidates if c["score"]), [])
    return check_names, comp_names


def raw_passed(metrics: dict[str, Any]) -> int:
    """Candidates that passed the sanity checks as drawn (before refinement)."""
    return passed_count(metrics["sanity_pass_rate"], metrics["num_samples"])


def headline(result: dict[str, Any]) -> str:
    """One line: the verdict, what was selected, how many passed as drawn, the score, and the
    input's beat confidence when it was measured (:func:`beat_summary`) and whether the decoded
    body is on the beat (:func:`body_beat_summary`)."""
    text = _song_headline(result) if result.get("phrases") else _phrase_headline(result)
    extra = [t for t in (body_beat_summary(result), beat_summary(result)) if t is not None]
    return ". ".join([text, *extra])


def _phrase_headline(result: dict[str, Any]) -> str:
    sel, m = result["selected"], result["metrics"]
    status = STATUS_TEXT.get(result.get("status", ""), result.get("status", ""))
    verdict = "passes" if sel["passed"] else "FAILED the sanity checks"
    refined = ", refined" if sel["refined"] else ""
    return (
        f"{status}: candidate {sel['index']} (seed {sel['seed']}) {verdict}{refined}; "
        f"{raw_passed(m)} of {m['num_samples']} candidates passed as drawn; "
        f"score {fmt(m['best_score'])}"
    )


def _song_headline(result: dict[str, Any]) -> str:
    phrases, m = result["phrases"], result["metrics"]
    verdict = "passes" if result["selected"]["passed"] else "FAILED the sanity checks"
    refined = sum(p.get("refined", False) for p in phrases)
    return (
        f"Song of {len(phrases)} phrases {verdict}; {raw_passed(m)} of {m['num_samples']} "
        f"candidates passed as drawn; {refined} of {len(phrases)} phrases refined; "
        f"score {fmt(m['best_score'])}"
    )


def refinement_summary(result: dict[str, Any]) -> str:
    """What refinement did and what it cost, e.g. 'Refinement: 4 of 4 phrases refined; 3.25 s
    of 4.56 s went to refinement'."""
    m = result["metrics"]
    cost = (
        f"{float(m['refinement_time_s'] or 0.0):.2f} s of "
        f"{float(m['total_time_s'] or 0.0):.2f} s went to refinement"
    )
    phrases = result.get("phrases")
    if phrases:
        refined = sum(p.get("refined", False) for p in phrases)
        text = f"Refinement: {refined} of {len(phrases)} phrases refined; {cost}"
        seams = result.get("refinement")
        if seams is not None:
            kept = "kept" if seams["accepted"] else "not kept"
            text += f"; the stitched song was refined at its seams ({kept}: {seams['reason']})"
        return text
    record = result.get("refinement")
    if record is None:
        return f"Refinement: not attempted; {cost}"
    kept = "kept" if record["accepted"] else "tried, not kept"
    return f"Refinement: {kept} ({record['reason']}); {cost}"


def phrase_rows(result: dict[str, Any]) -> list[list[str]]:
    """One row per phrase of a song, in the columns of :data:`PHRASE_HEADER`."""
    return [_phrase_row(p) for p in result.get("phrases") or []]


def _phrase_row(phrase: dict[str, Any]) -> list[str]:
    m, record = phrase["metrics"], phrase.get("refinement")
    refined = bool(phrase.get("refined", False))  # absent from result.json of older versions
    if record is not None:
        how = ("kept: " if record["accepted"] else "not kept: ") + record["reason"]
    else:
        how = "not attempted"
    if refined and not (record and record["accepted"]):
        how += "; refined with the song's seams"
    return [
        str(phrase["index"]),
        str(phrase["kind"]),
        f"{phrase['start_time']:.2f}",
        f"{phrase['end_time']:.2f}",
        str(m["num_samples"]),
        f"{raw_passed(m)} ({m['sanity_pass_rate']:.0%})",
        "yes" if refined else "no",
        how,
        fmt(m["best_score"]),
        on_the_beat(phrase.get("body_beat")),
        f"{float(m['refinement_time_s'] or 0.0):.2f}",
        f"{float(m['total_time_s'] or 0.0):.2f}",
    ]


def on_the_beat(record: dict[str, Any] | None) -> str:
    """'0.31, chance 0.22': the decoded body's BAS (music to motion) and its chance level."""
    if not record:
        return "–"
    return f"{record['music_to_motion']:.2f}, chance {record['chance']:.2f}"


def body_beat_summary(result: dict[str, Any]) -> str | None:
    """Whether the decoded body's speed dips fall on the music's beats, beside the chance level
    (None when result.json has no decoded body)."""
    record = result.get("body_beat")
    if not record:
        return None
    return (
        f"On the beat: {on_the_beat(record)} (the decoded body's speed dips against the music's "
        f"beats, BAS sigma {record['sigma_s']:.2f} s)"
    )


def beat_summary(result: dict[str, Any]) -> str | None:
    """The input's beat confidence in words (None when result.json has none)."""
    beat = result.get("beat")
    if not beat:
        return None
    figure = f"beat confidence {beat['confidence']:.3f} (level {beat['level']:.3f})"
    if beat["steady"]:
        return f"Beat: steady; {figure}"
    unreliable = ", ".join(beat["unreliable"])
    return f"Beat: NO steady beat found; {figure}; unreliable: {unreliable}"

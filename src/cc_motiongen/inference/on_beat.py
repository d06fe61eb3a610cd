"""Is the returned dance on the beat as a viewer sees it? The decoded body's BAS in the record.

``generate`` decodes the returned motion once (``render.decode``, as ``export --bvh`` does) and
measures the body's kinematic beats against the music (``validation.body_beats`` on the SMPL-24
joints): for the whole song and for each phrase (its frames, against the beats inside it), each
with its chance level, as :class:`~cc_motiongen.results.BodyBeat` records. The report says
"on the beat: 0.31, chance 0.22"; a figure near its chance level means the body's speed dips
do not follow the music.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from cc_motiongen.render.decode import DecodedMotion
from cc_motiongen.render.smpl import smpl24_joints
from cc_motiongen.results import BodyBeat, GenerationResult
from cc_motiongen.types import AudioCondition
from cc_motiongen.validation.body_beats import body_beats

MIN_FRAMES = 3


def body_beat(joints: np.ndarray, fps: float, beat_times: np.ndarray) -> BodyBeat | None:
    """The record of SMPL joints ``(F, 24, 3)`` against beats (seconds from their frame 0);
    None for a stretch too short to have a speed minimum."""
    if joints.shape[0] < MIN_FRAMES:
        return None
    b = body_beats(joints, fps, beat_times)
    return BodyBeat(b.music_to_motion, b.motion_to_music, b.chance, b.beats_per_s, b.sigma_s)


def with_body_beats(
    result: GenerationResult, decoded: DecodedMotion, condition: AudioCondition
) -> GenerationResult:
    """``result`` with the body's BAS for the whole motion and for each of a song's phrases."""
    joints = smpl24_joints(decoded.joints, decoded.skeleton)
    beats = np.asarray(condition.beat_times, dtype=np.float64)
    fps = decoded.fps
    phrases = tuple(
        replace(
            p,
            result=replace(
                p.result,
                body_beat=body_beat(
                    joints[p.start_frame : p.end_frame], fps, beats - p.start_frame / fps
                ),
            ),
        )
        for p in result.phrases
    )
    return replace(result, body_beat=body_beat(joints, fps, beats), phrases=phrases)

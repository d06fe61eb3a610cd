"""The dance player of ``report.html``: the decoded skeleton on a canvas,
synced to the music, with the beat timeline under it, all inline (no network).

What the page embeds, in one ``<script type="application/json" id="cc-player-data">``:

* per motion shown (the returned ``best.npy`` first, then up to :data:`SHOWN_CANDIDATES` - 1
  stored candidates in rank order): its world joint positions ``(F, J, 3)`` as little-endian
  int16 in base64 (``x = q * scale + offset``, ``scale`` at most 0.1 mm for a dance within 3 m)
  and the fixed camera of the MP4 (``render.video.camera_for``);
* the bone list (each joint's parent), the head joint, fps and duration;
* the song's beats, bars and phrases (``candidates.npz``, ``result.json``) for the timeline.

The music is re-encoded to Ogg Vorbis, mono, :data:`AUDIO_RATE` Hz (about 40 kbit/s; 16 s of
music add ~110 kB of base64) and cut or padded to the motion's duration, so the ``<audio>``
element lasts exactly as long as the motion. A generation from stored features has no music:
the player runs on its own clock, silently, and says so.

The motions are decoded by ``render.decode`` (motion matching, a fraction of a second) unless
the caller gives the decoded motion (the demo passes the one it wrote to ``dance.bvh``). The
player code is ``assets/player/player.js`` and ``player.css``.
"""

from __future__ import annotations

import base64
import html
import io
import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, TypedDict

import numpy as np

from cc_motiongen.errors import AudioError, CCMGError
from cc_motiongen.output.folder import BEST_NAME, CANDIDATES_NAME, ReportData
from cc_motiongen.output.record import ResultFile

if TYPE_CHECKING:  # torch-heavy: imported when the player is built
    from cc_motiongen.render.decode import DecodedMotion

SHOWN_CANDIDATES = 4  # the returned motion and at most three stored candidates
AUDIO_RATE = 22050
VORBIS_LEVEL = 0.7  # soundfile's compression_level: libsndfile's Vorbis quality 0.3
AUDIO_BLOCK_SECONDS = 10  # the encoder is handed the music this many seconds at a time
QUANT_MAX = 32000


@dataclass(frozen=True)
class Shown:
    """A motion of the player: its label and its decoding."""

    label: str
    motion: DecodedMotion


@dataclass(frozen=True)
class PlayerParts:
    """What the player is made of: the motions, the music (Ogg bytes or None), notes."""

    shown: list[Shown]
    audio: bytes | None
    notes: list[str]


# ---------------------------------------------------------------- motions


def _decode(z: np.ndarray, fps: float, source: str) -> DecodedMotion:
    from cc_motiongen.render.decode import decode_motion

    return decode_motion(z, fps, source=source)


def shown_motions(
    out: Path, data: ReportData, best: DecodedMotion | None
) -> tuple[list[Shown], list[str]]:
    """The returned motion (``best`` when given, else decoded here) and up to
    :data:`SHOWN_CANDIDATES` - 1 other stored candidates; notes for any not decodable."""
    notes: list[str] = []
    shown: list[Shown] = []
    try:
        motion = best if best is not None else _decode(data.best, data.fps, str(out / BEST_NAME))
        shown.append(Shown("returned motion (best.npy)", motion))
    except CCMGError as exc:
        notes.append(f"the returned motion cannot be drawn: {exc.message}")
    stored = data.arrays.get("motion", np.zeros((0, 0, 0)))
    ranks = {int(i): r for r, i in enumerate(data.arrays.get("index", []))}
    passed = data.arrays.get("passed", np.zeros(0, dtype=bool))
    for k, index in enumerate(data.arrays.get("motion_index", [])):
        if len(shown) >= SHOWN_CANDIDATES or np.array_equal(stored[k], data.best):
            continue
        rank = ranks.get(int(index), k)
        verdict = "passed" if rank < passed.size and passed[rank] else "failed"
        label = f"candidate {int(index)} (rank {rank}, {verdict})"
        try:
            source = f"{out / CANDIDATES_NAME}[motion][{k}]"
            shown.append(Shown(label, _decode(stored[k], data.fps, source)))
        except CCMGError as exc:
            notes.append(f"{label} cannot be drawn: {exc.message}")
    return shown, notes


class CameraPayload(TypedDict):
    """The fixed camera of the MP4, as the page's script reads it."""

    eye: list[float]
    basis: list[list[float]]
    focal: float


class MotionPayload(TypedDict):
    """One motion of the page's data (see the module)."""

    label: str
    frames: int
    joints: str  # int16 little-endian joints (F, J, 3), base64
    offset: list[float]
    scale: float
    camera: CameraPayload


def motion_payload(shown: Shown) -> MotionPayload:
    """One motion for the page: int16 joints in base64, offset and scale, the camera."""
    from cc_motiongen.render.video import camera_for

    joints = shown.motion.joints.astype(np.float64)  # (F, J, 3)
    offset = 0.5 * (joints.max(axis=(0, 1)) + joints.min(axis=(0, 1)))
    scale = max(float(np.abs(joints - offset).max()) / QUANT_MAX, 1e-6)
    quantised = np.round((joints - offset) / scale).astype("<i2")
    camera = camera_for(shown.motion)
    return {
        "label": shown.label,
        "frames": shown.motion.frames,
        "joints": base64.b64encode(quantised.tobytes()).decode("ascii"),
        "offset": offset.tolist(),
        "scale": scale,
        "camera": {
            "eye": camera.eye.round(6).tolist(),
            "basis": camera.basis.round(6).tolist(),
            "focal": camera.focal,
        },
    }


# ---------------------------------------------------------------- music


def music_file(out: Path, result: ResultFile) -> Path | None:
    """The song the folder was generated from (``input.audio`` as given, else beside the
    folder's files by its name); None for a generation from stored features or a lost file."""
    given = result.input.audio
    if not given:
        return None
    for path in (Path(given), out / Path(given).name):
        if path.is_file():
            return path
    return None


def ogg_audio(path: Path, duration: float) -> bytes:
    """The music as mono Ogg Vorbis at :data:`AUDIO_RATE`, exactly ``duration`` seconds long."""
    import soundfile as sf

    try:
        samples, rate = sf.read(path, dtype="float32", always_2d=True)
    except (RuntimeError, OSError) as exc:
        raise AudioError(f"the music cannot be read: {exc}", file=path) from exc
    mono = samples.mean(axis=1)
    if rate != AUDIO_RATE:  # scipy.signal costs a second of imports: only when resampling
        from scipy.signal import resample_poly

        mono = resample_poly(mono, AUDIO_RATE, rate).astype(np.float32)
    n = round(duration * AUDIO_RATE)
    mono = np.pad(mono[:n], (0, max(0, n - mono.size)))
    return vorbis_bytes(mono)


def vorbis_bytes(mono: np.ndarray) -> bytes:
    """Mono float32 samples at :data:`AUDIO_RATE` as Ogg Vorbis, written in blocks of
    :data:`AUDIO_BLOCK_SECONDS`: libsndfile 1.2.2 crashes (SIGSEGV) when one write call hands
    its Vorbis encoder about 95 s or more at once; block by block, any length encodes."""
    import soundfile as sf

    block = AUDIO_BLOCK_SECONDS * AUDIO_RATE
    buffer = io.BytesIO()
    with sf.SoundFile(
        buffer, "w", AUDIO_RATE, 1, format="OGG", subtype="VORBIS", compression_level=VORBIS_LEVEL
    ) as sink:
        for start in range(0, mono.size, block):
            sink.write(mono[start : start + block])
    return buffer.getvalue()


def player_parts(out: Path, data: ReportData, best: DecodedMotion | None = None) -> PlayerParts:
    """Everything the player embeds (see the module)."""
    shown, notes = shown_motions(out, data, best)
    audio = None
    music = music_file(out, data.result)
    if shown and music is not None:
        try:
            audio = ogg_audio(music, shown[0].motion.duration)
        except CCMGError as exc:
            notes.append(f"playing silently: {exc.message}")
    elif shown:
        given = data.result.input.audio
        why = f"the music file {given} is not found" if given else "generated from features"
        notes.append(f"playing silently ({why}: no song file)")
    return PlayerParts(shown, audio, notes)


# ---------------------------------------------------------------- the page's section


def _asset(name: str) -> str:
    return (resources.files("cc_motiongen") / "assets" / "player" / name).read_text("utf-8")


PLAYER_CSS = _asset("player.css")


class Timeline(TypedDict):
    """The timeline of the page's data: beats, bars and phrases (start, end), in seconds."""

    beats: list[float]
    bars: list[float]
    phrases: list[list[float]]


def _timeline(data: ReportData) -> Timeline:
    phrases = [[p.start_time, p.end_time] for p in data.result.phrases]
    return {
        "beats": np.asarray(data.arrays.get("beat_times", []), dtype=float).round(4).tolist(),
        "bars": np.asarray(data.arrays.get("bar_times", []), dtype=float).round(4).tolist(),
        "phrases": phrases,
    }


def player_html(parts: PlayerParts, data: ReportData) -> str:
    """The player's ``<section>``: canvases, controls, the audio, its data and its script."""
    notes = "".join(f'<p class="cc-note">{html.escape(n)}</p>' for n in parts.notes)
    if not parts.shown:
        return f'<section id="cc-player"><h2>The dance</h2>{notes}</section>'
    first = parts.shown[0].motion
    doc = {
        "fps": first.fps,
        "duration": first.duration,
        "parents": first.skeleton.parents.tolist(),
        "head": first.skeleton.names.index("Head"),
        "motions": [motion_payload(s) for s in parts.shown],
        **_timeline(data),
    }
    payload = json.dumps(doc, separators=(",", ":")).replace("</", "<\\/")
    options = "".join(
        f'<option value="{i}">{html.escape(s.label)}</option>' for i, s in enumerate(parts.shown)
    )
    choose = (
        f'<label>motion <select id="cc-choice">{options}</select></label>'
        if len(parts.shown) > 1
        else ""
    )
    audio = (
        '<audio id="cc-audio" preload="auto" src="data:audio/ogg;base64,'
        f'{base64.b64encode(parts.audio).decode("ascii")}"></audio>'
        if parts.audio is not None
        else ""
    )
    return (
        '<section id="cc-player"><h2>The dance</h2>'
        '<canvas id="cc-figure" width="640" height="480"></canvas>'
        '<canvas id="cc-timeline" width="640" height="56"></canvas>'
        '<div class="cc-controls"><button id="cc-play" type="button">play</button>'
        f'<input id="cc-seek" type="range" min="0" max="{first.duration:.4f}" step="any" '
        f'value="0"><span id="cc-time">0.00 s</span>{choose}</div>{audio}{notes}'
        f'<script type="application/json" id="cc-player-data">{payload}</script>'
        f"<script>{_asset('player.js')}</script></section>"
    )

"""``cc-motiongen generate``: options in, a generation folder with its report out
(``commands.generation``), or with ``--audio-dir`` a catalogue of songs (``commands.catalogue``).
:func:`summary_lines` is what the command prints."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from cc_motiongen.commands.options import (
    DEFAULT_BVH,
    DEFAULT_MP4,
    AllOption,
    AudioDirOption,
    AudioOption,
    BvhOption,
    ConfigOption,
    CountOption,
    EditOption,
    EtaOption,
    FeaturesOption,
    FromOption,
    GenerateOutOption,
    GuidanceOption,
    KeepChannelsOption,
    MaxCandidatesOption,
    MinPassingOption,
    ModelOption,
    Mp4Option,
    PathOption,
    RefineOption,
    SeedOption,
    StepsOption,
    ToOption,
    dance_path,
    echo,
    exit_with,
    settings_for,
)
from cc_motiongen.errors import ConfigError

if TYPE_CHECKING:
    from cc_motiongen.results import GenerationResult


def generate_command(
    out: GenerateOutOption,
    model: ModelOption = None,
    features: FeaturesOption = None,
    audio: AudioOption = None,
    candidates: CountOption = None,
    steps: StepsOption = None,
    guidance: GuidanceOption = None,
    eta: EtaOption = None,
    seed: SeedOption = None,
    all_candidates: AllOption = False,
    refine: RefineOption = None,
    min_passing: MinPassingOption = None,
    max_candidates: MaxCandidatesOption = None,
    config: ConfigOption = None,
    edit: EditOption = None,
    start: FromOption = None,
    end: ToOption = None,
    keep_channels: KeepChannelsOption = None,
    path: PathOption = None,
    audio_dir: AudioDirOption = None,
    bvh: BvhOption = None,
    mp4: Mp4Option = None,
) -> None:
    """Generate motion for a phrase (--features) or a whole song (--audio, phrase by phrase with
    continuity), or regenerate a stretch of an earlier song (--edit); write best.npy,
    candidates.npz, result.json and the report. Without --model the bundled model is used.
    With --audio-dir, every song of a folder (resumable; sharded over torchrun's ranks).
    --bvh / --mp4 also write the dance, decoded once for them and the report's player."""
    from cc_motiongen.commands.generation import generate_to_folder
    from cc_motiongen.inference.generation import GenerateOptions, edit_request

    options = GenerateOptions(
        model=model,
        store_all=all_candidates,
        refine=refine,
        num_candidates=candidates,
        steps=steps,
        guidance_scale=guidance,
        eta=eta,
        seed=seed,
        min_passing=min_passing,
        max_candidates=max_candidates,
    )
    if audio_dir is not None:  # a catalogue of songs: commands/catalogue.py
        if (bvh, mp4) != (None, None):
            raise ConfigError(
                "--bvh and --mp4 name one song's files: not with --audio-dir", key="--bvh/--mp4"
            )
        from cc_motiongen.commands.catalogue import catalogue_command

        exit_with(
            catalogue_command(
                audio_dir, out, settings_for(config), (features, audio, edit), options
            )
        )
    request = edit_request(edit, start, end, keep_channels, path)
    bvh_path = dance_path(out, bvh, DEFAULT_BVH, "--bvh")
    mp4_path = dance_path(out, mp4, DEFAULT_MP4, "--mp4")
    result = generate_to_folder(
        out,
        settings_for(config),
        options,
        features=features,
        audio=audio,
        edit=request,
        bvh=bvh_path,
        mp4=mp4_path,
    )
    verdict, *lines = summary_lines(result, out, bvh=bvh_path, mp4=mp4_path)
    passed = result.metrics.selected_passed
    echo(verdict if passed else f"warning: {verdict}", err=not passed)
    echo("\n".join(lines))


def summary_lines(
    result: GenerationResult,
    out: str | Path,
    *,
    bvh: Path | None = None,
    mp4: Path | None = None,
) -> list[str]:
    """What ``generate`` prints: the verdict, counts and where the time went, the files."""
    m = result.metrics
    refined = ""
    if result.phrases:
        refined = f", {sum(p.refined for p in result.phrases)} of {len(result.phrases)} phrases"
        refined += " refined"
    beat = result.body_beat
    on_beat = (
        []
        if beat is None
        else [f"on the beat: {beat.music_to_motion:.2f}, chance {beat.chance:.2f} (decoded body)"]
    )
    return [
        result.verdict.message,
        *on_beat,
        f"{m.num_samples} candidates, pass rate {m.sanity_pass_rate:.0%}{refined}, best score "
        f"{m.best_score:.3f}; time {m.total_time_s:.2f} s (diffusion {m.diffusion_time_s:.2f}, "
        f"validation {m.validation_time_s:.2f}, refinement {m.refinement_time_s:.2f})",
        f"wrote {out}/best.npy, candidates.npz, result.json, report.png, report.html",
        *(f"wrote {path}" for path in (bvh, mp4) if path is not None),
    ]

#!/usr/bin/env bash
# Train the bundled model from nothing, by the project's own commands (README, "The bundled model").
#
#   bash scripts/train_bundled.sh OUT [SHARED_DATA]
#
# OUT/corpus: the built-in corpus (64 synthesised tracks, seed 0) plus, on every training file of
# the real music (SHARED_DATA/music and SHARED_DATA/loops, default ../shared/data), COUPLINGS
# (default 8) of the built-in generator's dancers, each coupled to that file's own features (so
# the real music has about as many musical pairs as capture pairs), and the CMU takes of SHARED_DATA/mocap
# (subject 131) and SHARED_DATA/mocap-dance (subject 05, the CC_Base skeleton, read through its
# joint map) re-timed to its beats (`synth-data --audio DIR --mocap DIR`, OUT/mocap: both
# folders' takes). Two whole recordings are held out
# for evaluation and never enter the corpus: HELD_OUT below (evaluate them with
# `cc-motiongen evaluate --audio-dir OUT/heldout-music`). OUT/run: the training run, OUT/run/model
# the exported model (copy it to src/cc_motiongen/assets/model to ship it).
# TRACKS (default 64), COUPLINGS and CCMG_* settings (e.g. CCMG_RUN__MAX_STEPS) override for a smoke run;
# BUNDLED_CLI names the cc-motiongen to run (default .venv/bin/cc-motiongen).
set -euo pipefail
shopt -s nullglob  # a folder without .ogg or .flac files adds none
out=${1:?usage: bash scripts/train_bundled.sh OUT [SHARED_DATA]}
shared=${2:-$(dirname "$0")/../../shared/data}
here=$(cd "$(dirname "$0")/.." && pwd)
cli=${BUNDLED_CLI:-$here/.venv/bin/cc-motiongen}
HELD_OUT=("Kevin_MacLeod_-_Vibe_Ace.ogg" "Hungarian_Dance_number_5_-_Allegro_in_F_sharp_minor_(string_orchestra).ogg")

for dir in "$shared/music" "$shared/loops" "$shared/mocap" "$shared/mocap-dance"; do
  [ -d "$dir" ] || { echo "train_bundled: no folder $dir (expected the shared data: music, loops, mocap, mocap-dance)" >&2; exit 2; }
done
mkdir -p "$out/train-music" "$out/heldout-music" "$out/mocap"
for take in "$shared"/mocap/*.bvh "$shared"/mocap-dance/*.bvh; do
  ln -sfn "$(cd "$(dirname "$take")" && pwd)/$(basename "$take")" "$out/mocap/$(basename "$take")"
done
for file in "$shared"/music/*.ogg "$shared"/loops/*.flac; do
  name=$(basename "$file")
  target="$out/train-music"
  for held in "${HELD_OUT[@]}"; do [ "$name" = "$held" ] && target="$out/heldout-music"; done
  ln -sfn "$(cd "$(dirname "$file")" && pwd)/$name" "$target/$name"
done

start=$(date +%s)
"$cli" synth-data --out "$out/corpus" --tracks "${TRACKS:-64}" --seed 0
"$cli" synth-data --out "$out/corpus" --tracks 0 --audio "$out/train-music" --mocap "$out/mocap" \
  --couplings "${COUPLINGS:-8}"
"$cli" train --data "$out/corpus" --out "$out/run" --config "$here/configs/bundled.yaml"
echo "train_bundled: $(( $(date +%s) - start )) s of wall time; model $out/run/model"

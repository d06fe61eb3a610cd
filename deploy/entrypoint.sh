#!/usr/bin/env bash
# Container entrypoint of the training image (docs/cloud.md): start `cc-motiongen train` with
# --resume auto, so the first execution starts from scratch and a retried or re-executed task
# continues from the newest checkpoint. `exec` replaces this shell with the trainer, so SIGTERM
# from Cloud Run (delivered through tini) reaches the trainer itself, which checkpoints and exits.
#
# Environment (set on the Cloud Run Job by deploy-training.sh or cloudbuild-training.yaml):
#   CCMG_DATA_URL               training data root, local folder or gs://BUCKET/PATH (required)
#   CCMG_RUN_DIR                run folder handed to --out (default /home/ccmg/run)
#   CCMG_CLOUD__GCS_BUCKET   bucket the trainer mirrors checkpoints and the exported model to
#   CCMG_CLOUD__GCS_PREFIX   prefix inside that bucket, one per training run
#   CCMG_RUN__MAX_STEPS, CCMG_RUN__EPOCHS, CCMG_TRAINING__BATCH_SIZE, ... any setting
# Extra arguments (docker run IMAGE --max-steps 10) are passed on to `cc-motiongen train`.
set -euo pipefail

# An empty CCMG_* variable means "not set": Cloud Run cannot unset a variable per execution, and
# the settings loader would reject an empty number (CCMG_RUN__EPOCHS=).
for name in "${!CCMG_@}"; do
    if [[ -z "${!name}" ]]; then
        unset "$name"
    fi
done

if [[ -z "${CCMG_DATA_URL:-}" ]]; then
    echo "entrypoint: CCMG_DATA_URL is not set; set it to the training data root," \
        "e.g. CCMG_DATA_URL=gs://my-bucket/data (see docs/cloud.md)" >&2
    exit 2
fi
if [[ -z "${CCMG_CLOUD__GCS_BUCKET:-}" ]]; then
    echo "entrypoint: warning: CCMG_CLOUD__GCS_BUCKET is not set; checkpoints stay in" \
        "${CCMG_RUN_DIR:-/home/ccmg/run} and are lost when the container stops" >&2
fi

exec cc-motiongen train \
    --data "$CCMG_DATA_URL" \
    --out "${CCMG_RUN_DIR:-/home/ccmg/run}" \
    --resume auto \
    "$@"

#!/usr/bin/env bash
# Train CC-MotionGen on a Cloud Run Job with one GPU, from a laptop: build the training image,
# push it to Artifact Registry, deploy (or update) the job and start an execution. The same
# steps as deploy/cloudbuild-training.yaml; docs/cloud.md explains the bucket layout and resume.
# Written for bash 3.2 and later (macOS ships 3.2).
set -euo pipefail

usage() {
    cat <<'EOF'
Usage: deploy/deploy-training.sh [--dry-run] [--help]

Build the training image, push it to Artifact Registry, deploy (or update) a Cloud Run Job with
one GPU, and start one execution. Needs gcloud (authenticated: gcloud auth login) and docker.

Options:
  --dry-run   print every command it would run, run none of them
  -h, --help  show this help

Required environment variables:
  PROJECT_ID    Google Cloud project
  REGION        region with Cloud Run GPUs, e.g. us-central1, europe-west1, europe-west4
  GCS_BUCKET    bucket name (no gs://) for checkpoints, the exported model and, by default, data

Optional environment variables (default in brackets):
  GPU_TYPE      GPU of the job [nvidia-l4]
  JOB_NAME      Cloud Run Job name [cc-motiongen-train]
  REPOSITORY    Artifact Registry repository, created when missing [cc-motiongen]
  IMAGE         image to build and deploy
                [$REGION-docker.pkg.dev/$PROJECT_ID/$REPOSITORY/trainer:latest]
  GCS_PREFIX    prefix of this run in the bucket [cc-motiongen/$JOB_NAME]
  DATA_URL      training data root [gs://$GCS_BUCKET/data]
  MAX_STEPS     optimizer steps to train for in total [20000]
  EPOCHS        epochs to train for instead of MAX_STEPS when set [unset]
  BATCH_SIZE    batch size [32]
  CPU           vCPUs of the task [8]
  MEMORY        memory of the task [32Gi]
  TASK_TIMEOUT  limit of one task attempt [1h]
  MAX_RETRIES   attempts after a failed or preempted one, each resuming [3]
  TORCH_CUDA    CUDA build of torch baked into the image [cu128]
  SERVICE_ACCOUNT  identity the job runs as; needs read/write on the bucket
                [unset: the Compute Engine default service account]
  WAIT          1: wait for the execution to finish [0]

Running it again with the same JOB_NAME and GCS_PREFIX continues the same training run from
its newest checkpoint; a new GCS_PREFIX starts a new run.
EOF
}

fail() {
    echo "deploy-training: error: $*" >&2
    exit 2
}

# One word as a shell reads it back: bare when safe, else in single quotes (%q for a word that
# holds a single quote itself).
quote() {
    case "$1" in
        *\'*) printf '%q' "$1" ;;
        '' | *[!A-Za-z0-9_./:=,@%+-]*) printf "'%s'" "$1" ;;
        *) printf '%s' "$1" ;;
    esac
}

# Print a command (copy-paste ready), then run it unless this is a dry run.
run() {
    local word
    printf '+'
    for word in "$@"; do
        printf ' '
        quote "$word"
    done
    printf '\n'
    if [ "$DRY_RUN" = 0 ]; then
        "$@"
    fi
}

require_var() {
    local name=$1
    if [ -z "${!name:-}" ]; then
        fail "$name is not set; export $name=... first (deploy/deploy-training.sh --help)"
    fi
}

require_tool() {
    local tool=$1 hint=$2
    if ! command -v "$tool" >/dev/null 2>&1; then
        if [ "$DRY_RUN" = 1 ]; then
            echo "deploy-training: note: $tool is not on PATH; a real run would stop here" >&2
        else
            fail "$tool is not on PATH; $hint"
        fi
    fi
}

require_count() {
    local name=$1 min=$2 value=${!1}
    case "$value" in
        '' | *[!0-9]*) fail "$name must be a whole number, got '$value'" ;;
    esac
    if [ "$value" -lt "$min" ]; then
        fail "$name must be at least $min, got $value"
    fi
}

parse_args() {
    DRY_RUN=0
    while [ $# -gt 0 ]; do
        case "$1" in
            --dry-run) DRY_RUN=1 ;;
            -h | --help)
                usage
                exit 0
                ;;
            *) fail "unknown argument '$1' (try --help)" ;;
        esac
        shift
    done
}

read_config() {
    require_var PROJECT_ID
    require_var REGION
    require_var GCS_BUCKET
    case "$GCS_BUCKET" in
        gs://* | */*) fail "GCS_BUCKET is a bucket name such as my-bucket, got '$GCS_BUCKET'" ;;
    esac
    GPU_TYPE=${GPU_TYPE:-nvidia-l4}
    JOB_NAME=${JOB_NAME:-cc-motiongen-train}
    REPOSITORY=${REPOSITORY:-cc-motiongen}
    IMAGE=${IMAGE:-$REGION-docker.pkg.dev/$PROJECT_ID/$REPOSITORY/trainer:latest}
    GCS_PREFIX=${GCS_PREFIX:-cc-motiongen/$JOB_NAME}
    DATA_URL=${DATA_URL:-gs://$GCS_BUCKET/data}
    MAX_STEPS=${MAX_STEPS:-20000}
    EPOCHS=${EPOCHS:-}
    BATCH_SIZE=${BATCH_SIZE:-32}
    CPU=${CPU:-8}
    MEMORY=${MEMORY:-32Gi}
    TASK_TIMEOUT=${TASK_TIMEOUT:-1h}
    MAX_RETRIES=${MAX_RETRIES:-3}
    TORCH_CUDA=${TORCH_CUDA:-cu128}
    SERVICE_ACCOUNT=${SERVICE_ACCOUNT:-}
    WAIT=${WAIT:-0}
    require_count MAX_STEPS 1
    require_count BATCH_SIZE 1
    require_count MAX_RETRIES 0
    case "$WAIT" in
        0 | 1) ;;
        *) fail "WAIT must be 0 or 1, got '$WAIT'" ;;
    esac
    if [ -n "$EPOCHS" ]; then
        require_count EPOCHS 1
    fi
}

# The training length and batch size, as the settings loader reads them (config.py).
training_env() {
    local vars="CCMG_RUN__MAX_STEPS=$MAX_STEPS,CCMG_TRAINING__BATCH_SIZE=$BATCH_SIZE"
    if [ -n "$EPOCHS" ]; then
        vars="$vars,CCMG_RUN__EPOCHS=$EPOCHS"
    fi
    printf '%s' "$vars"
}

ensure_repository() {
    local where=(--project "$PROJECT_ID" --location "$REGION")
    if [ "$DRY_RUN" = 1 ]; then
        run gcloud artifacts repositories describe "$REPOSITORY" "${where[@]}"
        echo "# only when the describe fails (the repository does not exist yet):"
    elif gcloud artifacts repositories describe "$REPOSITORY" "${where[@]}" >/dev/null 2>&1; then
        return 0
    fi
    run gcloud artifacts repositories create "$REPOSITORY" "${where[@]}" \
        --repository-format docker --description "CC-MotionGen training images"
}

build_and_push() {
    run gcloud auth configure-docker "$REGION-docker.pkg.dev" --quiet
    # Cloud Run runs linux/amd64 images; --platform keeps an Apple-silicon laptop honest.
    run docker build --platform linux/amd64 --file deploy/Dockerfile \
        --build-arg "TORCH_CUDA=$TORCH_CUDA" --tag "$IMAGE" .
    run docker push "$IMAGE"
}

# Optional flags are collected in arrays and expanded as ${a[@]+"${a[@]}"}: bash before 4.4
# calls an empty "${a[@]}" unbound under set -u.
deploy_job() {
    local env_vars="CCMG_DATA_URL=$DATA_URL,CCMG_CLOUD__GCS_BUCKET=$GCS_BUCKET"
    env_vars="$env_vars,CCMG_CLOUD__GCS_PREFIX=$GCS_PREFIX,$(training_env)"
    local identity=()
    if [ -n "$SERVICE_ACCOUNT" ]; then
        identity=(--service-account "$SERVICE_ACCOUNT")
    fi
    run gcloud run jobs deploy "$JOB_NAME" --project "$PROJECT_ID" --region "$REGION" \
        --image "$IMAGE" --gpu 1 --gpu-type "$GPU_TYPE" --no-gpu-zonal-redundancy \
        --cpu "$CPU" --memory "$MEMORY" --task-timeout "$TASK_TIMEOUT" \
        --max-retries "$MAX_RETRIES" --tasks 1 --set-env-vars "$env_vars" \
        ${identity[@]+"${identity[@]}"}
}

execute_job() {
    local wait=()
    if [ "$WAIT" = 1 ]; then
        wait=(--wait)
    fi
    run gcloud run jobs execute "$JOB_NAME" --project "$PROJECT_ID" --region "$REGION" \
        --update-env-vars "$(training_env)" ${wait[@]+"${wait[@]}"}
}

main() {
    parse_args "$@"
    read_config
    require_tool gcloud "install the Google Cloud CLI: https://cloud.google.com/sdk/docs/install"
    require_tool docker "install Docker, or build in the cloud with deploy/cloudbuild-training.yaml"
    cd "$(dirname "${BASH_SOURCE[0]}")/.."
    ensure_repository
    build_and_push
    deploy_job
    execute_job
    echo "# checkpoints: gs://$GCS_BUCKET/$GCS_PREFIX/checkpoints/"
    echo "# exported model: gs://$GCS_BUCKET/$GCS_PREFIX/model/"
}

main "$@"

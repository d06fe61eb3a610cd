---
# Cloud Build: build the training image, push it to Artifact Registry, deploy (or update) the
# Cloud Run Job with one GPU, and start one execution (docs/cloud.md). From the repository root:
#
#   gcloud builds submit --config deploy/cloudbuild-training.yaml \
#     --substitutions _GCS_BUCKET=my-bucket,_REGION=us-central1,_MAX_STEPS=20000
#
# deploy/deploy-training.sh runs the same steps from a laptop. Empty _GCS_PREFIX means
# cc-motiongen/<_JOB_NAME>; empty _DATA_URL means gs://<_GCS_BUCKET>/data; empty _EPOCHS leaves
# the training length to _MAX_STEPS; empty _SERVICE_ACCOUNT runs the job as the Compute Engine
# default service account (it needs read/write access to the bucket).
substitutions:
  _REGION: us-central1
  _REPOSITORY: cc-motiongen
  _IMAGE_NAME: trainer
  _JOB_NAME: cc-motiongen-train
  _GCS_BUCKET: ""
  _GCS_PREFIX: ""
  _DATA_URL: ""
  _GPU_TYPE: nvidia-l4
  _CPU: "8"
  _MEMORY: 32Gi
  _TASK_TIMEOUT: 1h
  _MAX_RETRIES: "3"
  _MAX_STEPS: "20000"
  _EPOCHS: ""
  _BATCH_SIZE: "32"
  _TORCH_CUDA: cu128
  _SERVICE_ACCOUNT: ""

options:
  # Substitutions reach the `script` steps as environment variables (optional ones are read
  # with ${NAME:-} in case an empty one is not mapped).
  automapSubstitutions: true
  substitutionOption: ALLOW_LOOSE
  machineType: E2_HIGHCPU_8
  logging: CLOUD_LOGGING_ONLY

# The CUDA build of torch makes a large first build; later builds reuse the cached layers.
timeout: 3600s

steps:
  - id: check
    name: gcr.io/google.com/cloudsdktool/cloud-sdk:slim
    script: |
      #!/usr/bin/env bash
      set -euo pipefail
      if [[ -z "${_GCS_BUCKET:-}" ]]; then
        echo "cloudbuild: set the bucket: --substitutions _GCS_BUCKET=my-bucket" >&2
        exit 1
      fi
      if ! gcloud artifacts repositories describe "${_REPOSITORY}" \
          --location "${_REGION}" >/dev/null 2>&1; then
        gcloud artifacts repositories create "${_REPOSITORY}" \
          --repository-format docker --location "${_REGION}" \
          --description "CC-MotionGen training images"
      fi

  - id: pull-cache
    name: gcr.io/cloud-builders/docker
    entrypoint: bash
    args:
      - -c
      - >-
        docker pull ${_REGION}-docker.pkg.dev/$PROJECT_ID/${_REPOSITORY}/${_IMAGE_NAME}:latest
        || echo "no cached image yet: building from scratch"

  - id: build
    name: gcr.io/cloud-builders/docker
    args:
      - build
      - --file
      - deploy/Dockerfile
      - --build-arg
      - TORCH_CUDA=${_TORCH_CUDA}
      - --build-arg
      - BUILDKIT_INLINE_CACHE=1
      - --cache-from
      - ${_REGION}-docker.pkg.dev/$PROJECT_ID/${_REPOSITORY}/${_IMAGE_NAME}:latest
      - --tag
      - ${_REGION}-docker.pkg.dev/$PROJECT_ID/${_REPOSITORY}/${_IMAGE_NAME}:$BUILD_ID
      - --tag
      - ${_REGION}-docker.pkg.dev/$PROJECT_ID/${_REPOSITORY}/${_IMAGE_NAME}:latest
      - .

  - id: push
    name: gcr.io/cloud-builders/docker
    args:
      - push
      - --all-tags
      - ${_REGION}-docker.pkg.dev/$PROJECT_ID/${_REPOSITORY}/${_IMAGE_NAME}

  - id: deploy
    name: gcr.io/google.com/cloudsdktool/cloud-sdk:slim
    env:
      - IMAGE=${_REGION}-docker.pkg.dev/$PROJECT_ID/${_REPOSITORY}/${_IMAGE_NAME}:$BUILD_ID
    script: |
      #!/usr/bin/env bash
      set -euo pipefail
      env_vars="CCMG_DATA_URL=${_DATA_URL:-gs://${_GCS_BUCKET}/data}"
      env_vars+=",CCMG_CLOUD__GCS_BUCKET=${_GCS_BUCKET}"
      env_vars+=",CCMG_CLOUD__GCS_PREFIX=${_GCS_PREFIX:-cc-motiongen/${_JOB_NAME}}"
      env_vars+=",CCMG_RUN__MAX_STEPS=${_MAX_STEPS}"
      env_vars+=",CCMG_TRAINING__BATCH_SIZE=${_BATCH_SIZE}"
      if [[ -n "${_EPOCHS:-}" ]]; then
        env_vars+=",CCMG_RUN__EPOCHS=${_EPOCHS}"
      fi
      identity=()
      if [[ -n "${_SERVICE_ACCOUNT:-}" ]]; then
        identity=(--service-account "${_SERVICE_ACCOUNT}")
      fi
      gcloud run jobs deploy "${_JOB_NAME}" \
        --image "${IMAGE}" \
        --region "${_REGION}" \
        --gpu 1 \
        --gpu-type "${_GPU_TYPE}" \
        --no-gpu-zonal-redundancy \
        --cpu "${_CPU}" \
        --memory "${_MEMORY}" \
        --task-timeout "${_TASK_TIMEOUT}" \
        --max-retries "${_MAX_RETRIES}" \
        --tasks 1 \
        --set-env-vars "${env_vars}" \
        ${identity[@]+"${identity[@]}"}

  - id: execute
    name: gcr.io/google.com/cloudsdktool/cloud-sdk:slim
    script: |
      #!/usr/bin/env bash
      set -euo pipefail
      overrides="CCMG_RUN__MAX_STEPS=${_MAX_STEPS},CCMG_TRAINING__BATCH_SIZE=${_BATCH_SIZE}"
      if [[ -n "${_EPOCHS:-}" ]]; then
        overrides+=",CCMG_RUN__EPOCHS=${_EPOCHS}"
      fi
      # No --wait: training outlives this build; follow it with `gcloud run jobs executions`.
      gcloud run jobs execute "${_JOB_NAME}" \
        --region "${_REGION}" \
        --update-env-vars "${overrides}"

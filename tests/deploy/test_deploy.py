"""Cloud training deployment (docs/cloud.md): deploy-training.sh and Cloud Build.

The script runs for real against fake ``gcloud``/``docker`` executables that record their argv;
the Cloud Build file's shell steps run under bash exactly as Cloud Build runs them (substitutions
mapped to environment variables), and its docker steps are checked after substitution.
"""

from __future__ import annotations

import re
import shlex
import subprocess
from pathlib import Path

import pytest
import yaml
from deploy_fakes import REPO, FakeBin, lint_tool

SCRIPT = REPO / "deploy" / "deploy-training.sh"
CLOUDBUILD = REPO / "deploy" / "cloudbuild-training.yaml"
REQUIRED = {"PROJECT_ID": "demo-project", "REGION": "europe-west4", "GCS_BUCKET": "demo-bucket"}
IMAGE = "europe-west4-docker.pkg.dev/demo-project/cc-motiongen/trainer:latest"
DOCUMENTED = {  # variable -> default that --help must show (None: required, no default)
    "PROJECT_ID": None,
    "REGION": None,
    "GCS_BUCKET": None,
    "GPU_TYPE": "nvidia-l4",
    "JOB_NAME": "cc-motiongen-train",
    "IMAGE": "trainer:latest",
    "MAX_STEPS": "20000",
    "EPOCHS": "unset",
    "BATCH_SIZE": "32",
}


def printed_commands(stdout: str) -> list[list[str]]:
    """The commands a run echoed ('+ cmd args'), split the way a shell would."""
    return [shlex.split(line[2:]) for line in stdout.splitlines() if line.startswith("+ ")]


def command(commands: list[list[str]], *prefix: str) -> list[str]:
    """The one command that starts with these words."""
    found = [argv for argv in commands if argv[: len(prefix)] == list(prefix)]
    assert len(found) == 1, f"expected one {' '.join(prefix)!r} command, got {found}"
    return found[0]


def flag_value(argv: list[str], flag: str) -> str:
    assert flag in argv, f"{flag} missing from {argv}"
    return argv[argv.index(flag) + 1]


def env_pairs(value: str) -> dict[str, str]:
    return dict(pair.split("=", 1) for pair in value.split(","))


def test_deploy_scripts_pass_shellcheck() -> None:
    scripts = [SCRIPT, REPO / "deploy" / "entrypoint.sh"]
    result = subprocess.run(
        [lint_tool("shellcheck"), "--severity=style", *scripts], capture_output=True, text=True
    )
    assert (result.returncode, result.stdout + result.stderr) == (0, "")


def test_yaml_files_pass_yamllint_strict() -> None:
    files = [CLOUDBUILD, REPO / ".hadolint.yaml", REPO / ".yamllint"]
    result = subprocess.run(
        [lint_tool("yamllint"), "--strict", "-c", REPO / ".yamllint", *files],
        capture_output=True,
        text=True,
    )
    assert (result.returncode, result.stdout + result.stderr) == (0, "")


def test_help_documents_every_variable_with_its_default(fake_bin: FakeBin) -> None:
    result = fake_bin.run([str(SCRIPT), "--help"])
    assert result.returncode == 0
    lines = {line.split()[0]: line for line in result.stdout.splitlines() if line[:2] == "  "}
    for name, default in DOCUMENTED.items():
        assert name in lines, f"--help does not document {name}"
        if default is not None:
            assert default in result.stdout, f"--help does not show {name}'s default {default}"
    assert "--dry-run" in result.stdout and fake_bin.calls() == []
    # Every variable the script reads with a default (${NAME:-...}) is in --help as well.
    read = set(re.findall(r"\$\{([A-Z_]+):-", SCRIPT.read_text())) | set(REQUIRED)
    assert read <= set(lines), f"undocumented: {sorted(read - set(lines))}"


def test_dry_run_prints_build_push_deploy_and_execute_without_calling_gcloud(
    fake_bin: FakeBin,
) -> None:
    result = fake_bin.run(
        [str(SCRIPT), "--dry-run"],
        **REQUIRED,
        GPU_TYPE="nvidia-rtx-pro-6000",
        MAX_STEPS="1234",
        EPOCHS="7",
        BATCH_SIZE="16",
    )
    assert result.returncode == 0, result.stderr
    assert fake_bin.calls() == [], "a dry run must not call gcloud or docker"
    commands = printed_commands(result.stdout)

    build = command(commands, "docker", "build")
    assert flag_value(build, "--file") == "deploy/Dockerfile"
    assert flag_value(build, "--tag") == IMAGE and build[-1] == "."
    assert command(commands, "docker", "push") == ["docker", "push", IMAGE]

    deploy = command(commands, "gcloud", "run", "jobs", "deploy", "cc-motiongen-train")
    assert flag_value(deploy, "--gpu") == "1"
    assert flag_value(deploy, "--gpu-type") == "nvidia-rtx-pro-6000"
    assert flag_value(deploy, "--image") == IMAGE
    job_env = env_pairs(flag_value(deploy, "--set-env-vars"))
    assert job_env["CCMG_CLOUD__GCS_BUCKET"] == "demo-bucket"
    assert job_env["CCMG_CLOUD__GCS_PREFIX"] == "cc-motiongen/cc-motiongen-train"
    assert job_env["CCMG_DATA_URL"] == "gs://demo-bucket/data"

    execute = command(commands, "gcloud", "run", "jobs", "execute", "cc-motiongen-train")
    assert env_pairs(flag_value(execute, "--update-env-vars")) == {
        "CCMG_RUN__MAX_STEPS": "1234",
        "CCMG_RUN__EPOCHS": "7",
        "CCMG_TRAINING__BATCH_SIZE": "16",
    }


def test_real_run_calls_the_tools_with_exactly_the_dry_run_commands(fake_bin: FakeBin) -> None:
    variables = {**REQUIRED, "MAX_STEPS": "50", "WAIT": "1", "FAKE_NO_REPO": "1"}
    dry = fake_bin.run([str(SCRIPT), "--dry-run"], **variables)
    result = fake_bin.run([str(SCRIPT)], **variables)
    assert result.returncode == 0, result.stderr
    calls = fake_bin.calls()
    assert calls == printed_commands(dry.stdout), "the dry run must print what a real run runs"
    assert calls[0][:3] == ["gcloud", "artifacts", "repositories"] and calls[0][3] == "describe"
    assert calls[1][3] == "create", "a missing repository is created"
    assert [call[0:2] for call in calls[3:5]] == [["docker", "build"], ["docker", "push"]]
    assert calls[-1][3] == "execute" and calls[-1][-1] == "--wait"
    assert flag_value(calls[-1], "--update-env-vars").startswith("CCMG_RUN__MAX_STEPS=50,")


def test_existing_repository_is_not_created_again(fake_bin: FakeBin) -> None:
    result = fake_bin.run([str(SCRIPT)], **REQUIRED)
    assert result.returncode == 0, result.stderr
    verbs = [call[3] for call in fake_bin.calls() if call[1:3] == ["artifacts", "repositories"]]
    assert verbs == ["describe"]


@pytest.mark.parametrize("missing", sorted(REQUIRED))
def test_missing_required_variable_is_named(fake_bin: FakeBin, missing: str) -> None:
    variables = {name: value for name, value in REQUIRED.items() if name != missing}
    result = fake_bin.run([str(SCRIPT)], **variables)
    assert result.returncode == 2
    assert f"{missing} is not set" in result.stderr
    assert fake_bin.calls() == []


def test_missing_gcloud_is_a_clear_error(fake_bin: FakeBin) -> None:
    (fake_bin.path / "gcloud").unlink()
    result = fake_bin.run([str(SCRIPT)], **REQUIRED)
    assert result.returncode == 2
    assert "gcloud is not on PATH" in result.stderr
    assert "cloud.google.com/sdk" in result.stderr
    assert fake_bin.calls() == []
    dry = fake_bin.run([str(SCRIPT), "--dry-run"], **REQUIRED)
    assert dry.returncode == 0 and "gcloud is not on PATH" in dry.stderr


@pytest.mark.parametrize(
    ("name", "value", "message"),
    [
        ("BATCH_SIZE", "lots", "BATCH_SIZE must be a whole number"),
        ("MAX_STEPS", "0", "MAX_STEPS must be at least 1"),
        ("EPOCHS", "2.5", "EPOCHS must be a whole number"),
        ("GCS_BUCKET", "gs://demo-bucket", "GCS_BUCKET is a bucket name"),
        ("WAIT", "yes", "WAIT must be 0 or 1"),
    ],
)
def test_bad_values_are_rejected_before_any_command(
    fake_bin: FakeBin, name: str, value: str, message: str
) -> None:
    result = fake_bin.run([str(SCRIPT)], **{**REQUIRED, name: value})
    assert result.returncode == 2 and message in result.stderr
    assert fake_bin.calls() == []


def test_unknown_argument_is_rejected(fake_bin: FakeBin) -> None:
    result = fake_bin.run([str(SCRIPT), "--dryrun"], **REQUIRED)
    assert result.returncode == 2 and "unknown argument '--dryrun'" in result.stderr


# ---------------------------------------------------------------- Cloud Build


def cloudbuild() -> dict:
    return yaml.safe_load(CLOUDBUILD.read_text())


def step(doc: dict, step_id: str) -> dict:
    return next(s for s in doc["steps"] if s["id"] == step_id)


def substitute(text: str, values: dict[str, str]) -> str:
    """Cloud Build's substitution of $NAME / ${NAME}; an unknown name is an error there too."""

    def one(match: re.Match[str]) -> str:
        name = match.group(1) or match.group(2)
        assert name in values, f"{name} is neither a substitution nor built in"
        return values[name]

    return re.sub(r"\$\{(\w+)\}|\$(\w+)", one, text)


def run_script_step(fake_bin: FakeBin, tmp_path: Path, step_id: str, **overrides: str):
    """Run a `script` step under bash with the substitutions as environment (automap)."""
    doc = cloudbuild()
    values = {**doc["substitutions"], "PROJECT_ID": "demo-project", "BUILD_ID": "b-1", **overrides}
    for entry in step(doc, step_id).get("env", []):  # substituted by Cloud Build, then exported
        name, value = substitute(entry, values).split("=", 1)
        values[name] = value
    script = tmp_path / f"{step_id}.sh"
    script.write_text(step(doc, step_id)["script"])
    return fake_bin.run(["bash", str(script)], **values)


def test_cloudbuild_steps_build_push_deploy_execute_in_order() -> None:
    doc = cloudbuild()
    assert [s["id"] for s in doc["steps"]] == [
        "check",
        "pull-cache",
        "build",
        "push",
        "deploy",
        "execute",
    ]
    assert doc["options"]["automapSubstitutions"] is True
    for name in ("_REGION", "_GPU_TYPE", "_MEMORY", "_CPU", "_TASK_TIMEOUT", "_MAX_RETRIES"):
        assert name in doc["substitutions"]
    for name in ("_MAX_STEPS", "_EPOCHS", "_BATCH_SIZE", "_GCS_BUCKET", "_GCS_PREFIX"):
        assert name in doc["substitutions"]
    used = set(re.findall(r"\$\{(_\w+)", CLOUDBUILD.read_text().split("steps:", 1)[1]))
    assert used == set(doc["substitutions"]), "every substitution is used, none undeclared"


def test_cloudbuild_docker_steps_build_and_push_one_image() -> None:
    doc = cloudbuild()
    values = {**doc["substitutions"], "PROJECT_ID": "demo-project", "BUILD_ID": "b-1"}
    build = [substitute(arg, values) for arg in step(doc, "build")["args"]]
    push = [substitute(arg, values) for arg in step(doc, "push")["args"]]
    image = "us-central1-docker.pkg.dev/demo-project/cc-motiongen/trainer"
    assert build[0] == "build" and flag_value(build, "--file") == "deploy/Dockerfile"
    assert f"{image}:b-1" in build and f"{image}:latest" in build and build[-1] == "."
    assert push == ["push", "--all-tags", image]


def test_cloudbuild_check_step_demands_a_bucket(fake_bin: FakeBin, tmp_path: Path) -> None:
    result = run_script_step(fake_bin, tmp_path, "check")
    assert result.returncode == 1 and "_GCS_BUCKET" in result.stderr
    result = run_script_step(fake_bin, tmp_path, "check", _GCS_BUCKET="b", FAKE_NO_REPO="1")
    assert result.returncode == 0, result.stderr
    assert [call[3] for call in fake_bin.calls()] == ["describe", "create"]


@pytest.mark.parametrize("account", ["", "trainer@demo-project.iam.gserviceaccount.com"])
def test_cloudbuild_deploy_step_matches_the_laptop_script(
    fake_bin: FakeBin, tmp_path: Path, account: str
) -> None:
    result = run_script_step(
        fake_bin,
        tmp_path,
        "deploy",
        _GCS_BUCKET="demo-bucket",
        _REGION="europe-west4",
        _SERVICE_ACCOUNT=account,
    )
    assert result.returncode == 0, result.stderr
    (cloud,) = fake_bin.calls()
    laptop = fake_bin.run([str(SCRIPT), "--dry-run"], **REQUIRED, SERVICE_ACCOUNT=account)
    script = command(printed_commands(laptop.stdout), "gcloud", "run", "jobs", "deploy")
    assert flag_value(cloud, "--gpu") == "1" and flag_value(cloud, "--gpu-type") == "nvidia-l4"
    assert flag_value(cloud, "--image").endswith("/cc-motiongen/trainer:b-1")
    flags = {arg for arg in cloud if arg.startswith("--")}
    assert flags == {arg for arg in script if arg.startswith("--")} - {"--project"}
    assert ("--service-account" in flags) == bool(account)
    for flag in ("--cpu", "--memory", "--task-timeout", "--max-retries", "--region"):
        assert flag_value(cloud, flag) == flag_value(script, flag), flag
    cloud_env = env_pairs(flag_value(cloud, "--set-env-vars"))
    assert cloud_env == env_pairs(flag_value(script, "--set-env-vars"))


@pytest.mark.parametrize(("epochs", "expected"), [("", None), ("12", "12")])
def test_cloudbuild_execute_step_passes_length_and_batch_size(
    fake_bin: FakeBin, tmp_path: Path, epochs: str, expected: str | None
) -> None:
    result = run_script_step(
        fake_bin, tmp_path, "execute", _MAX_STEPS="777", _BATCH_SIZE="8", _EPOCHS=epochs
    )
    assert result.returncode == 0, result.stderr
    (call,) = fake_bin.calls()
    assert call[:5] == ["gcloud", "run", "jobs", "execute", "cc-motiongen-train"]
    overrides = env_pairs(flag_value(call, "--update-env-vars"))
    assert overrides["CCMG_RUN__MAX_STEPS"] == "777"
    assert overrides["CCMG_TRAINING__BATCH_SIZE"] == "8"
    assert overrides.get("CCMG_RUN__EPOCHS") == expected


def test_docs_and_cloudbuild_cover_every_script_variable(fake_bin: FakeBin) -> None:
    """docs/cloud.md's table lists each variable; Cloud Build has a `_NAME` for each of them."""
    help_text = fake_bin.run([str(SCRIPT), "--help"]).stdout
    variables = {line.split()[0] for line in help_text.splitlines() if re.match(r"  [A-Z]", line)}
    assert set(DOCUMENTED) <= variables
    docs = (REPO / "docs" / "cloud.md").read_text()
    for name in variables:
        assert f"`{name}`" in docs, f"docs/cloud.md does not describe {name}"
    laptop_only = {"PROJECT_ID", "IMAGE", "WAIT"}  # built in / _IMAGE_NAME / laptop only
    missing = {f"_{n}" for n in variables - laptop_only} - set(cloudbuild()["substitutions"])
    assert not missing, f"no Cloud Build substitution for {sorted(missing)}"

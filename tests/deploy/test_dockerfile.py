"""The training image: lint, layer order, pinned install, entrypoint and signals.

The Dockerfile is read instruction by instruction; its entrypoint script runs for real, with a
fake ``cc-motiongen`` on PATH that records its argv and pid and checkpoints on SIGTERM.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import yaml
from deploy_fakes import REPO, FakeBin, lint_tool

from cc_motiongen.config import Settings

DOCKERFILE = REPO / "deploy" / "Dockerfile"
ENTRYPOINT = REPO / "deploy" / "entrypoint.sh"
SETUP = REPO / "scripts" / "setup.sh"
RUNTIME_TXT = "requirements/runtime.txt"
FAKE_TRAINER = """#!{python}
import json, os, signal, sys, time
out = os.environ["FAKE_OUT"]
def checkpoint(signum, frame):
    open(os.path.join(out, "checkpointed"), "w").write(str(signum))
    sys.exit(0)
signal.signal(signal.SIGTERM, checkpoint)
env = {{k: v for k, v in os.environ.items() if k.startswith("CCMG_")}}
with open(os.path.join(out, "call.json"), "w") as f:
    json.dump({{"argv": sys.argv[1:], "pid": os.getpid(), "env": env}}, f)
if os.environ.get("FAKE_TRAIN_FOREVER"):
    while True:
        time.sleep(0.05)
"""


def instructions() -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) of the Dockerfile, continuation lines joined, comments dropped."""
    joined: list[str] = []
    pending = ""
    for raw in DOCKERFILE.read_text().splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        pending += line[:-1] + " " if line.endswith("\\") else line
        if not line.endswith("\\"):
            joined.append(pending)
            pending = ""
    return [(text.split(None, 1)[0].upper(), text.split(None, 1)[1]) for text in joined]


def index_of(kind: str, pattern: str) -> int:
    """Position of the first instruction of this kind whose arguments match the pattern."""
    for i, (name, args) in enumerate(instructions()):
        if name == kind and re.search(pattern, args):
            return i
    raise AssertionError(f"no {kind} matching {pattern!r} in {DOCKERFILE}")


def env_keys() -> set[str]:
    keys: set[str] = set()
    for name, args in instructions():
        if name == "ENV":
            keys |= set(re.findall(r"(\w+)=", args))
    return keys


def test_dockerfile_passes_hadolint() -> None:
    result = subprocess.run(
        [lint_tool("hadolint"), "--no-color", "--config", REPO / ".hadolint.yaml", DOCKERFILE],
        capture_output=True,
        text=True,
    )
    assert (result.returncode, result.stdout + result.stderr) == (0, "")


def test_every_ignored_hadolint_rule_says_why() -> None:
    text = (REPO / ".hadolint.yaml").read_text()
    ignored = yaml.safe_load(text).get("ignored", [])
    lines = text.splitlines()
    for rule in ignored:
        at = lines.index(f"  - {rule}")
        reason = lines[at - 1].strip()
        assert reason.startswith("#") and len(reason.split()) > 4, f"{rule} has no reason"


def test_entrypoint_is_exec_form_and_runs_the_entrypoint_script() -> None:
    found = [args for name, args in instructions() if name == "ENTRYPOINT"]
    assert len(found) == 1
    argv = json.loads(found[0])  # exec form is a JSON array; shell form would not parse
    assert argv[-1] == "/usr/local/bin/ccmg-entrypoint"
    assert argv[:2] == ["/usr/bin/tini", "--"], "an init forwards signals and reaps workers"
    assert index_of("COPY", r"^deploy/entrypoint\.sh /usr/local/bin/ccmg-entrypoint$") >= 0
    assert not [name for name, _ in instructions() if name in ("CMD", "HEALTHCHECK")]
    assert os.access(ENTRYPOINT, os.X_OK)


def test_entrypoint_script_execs_train_with_resume_auto(fake_bin: FakeBin, tmp_path: Path) -> None:
    fake_bin.add_script("cc-motiongen", FAKE_TRAINER.format(python=sys.executable))
    proc = subprocess.Popen(
        [str(ENTRYPOINT), "--max-steps", "5"],
        env=fake_bin.env(
            FAKE_OUT=str(tmp_path),
            CCMG_DATA_URL="gs://demo-bucket/data",
            CCMG_RUN_DIR="/tmp/run",
            CCMG_CLOUD__GCS_BUCKET="demo-bucket",
            CCMG_RUN__EPOCHS="",
            CCMG_TRAINING__BATCH_SIZE="16",
        ),
    )
    assert proc.wait(timeout=60) == 0
    call = json.loads((tmp_path / "call.json").read_text())
    assert call["argv"] == [
        "train",
        "--data",
        "gs://demo-bucket/data",
        "--out",
        "/tmp/run",
        "--resume",
        "auto",
        "--max-steps",
        "5",
    ]
    assert call["pid"] == proc.pid, "exec: the trainer replaces the shell, so signals reach it"
    assert "CCMG_RUN__EPOCHS" not in call["env"], "an empty variable counts as unset"
    assert call["env"]["CCMG_TRAINING__BATCH_SIZE"] == "16"


def test_sigterm_to_the_entrypoint_reaches_the_trainer(fake_bin: FakeBin, tmp_path: Path) -> None:
    fake_bin.add_script("cc-motiongen", FAKE_TRAINER.format(python=sys.executable))
    env = fake_bin.env(FAKE_OUT=str(tmp_path), FAKE_TRAIN_FOREVER="1", CCMG_DATA_URL="/data")
    proc = subprocess.Popen([str(ENTRYPOINT)], env=env, stderr=subprocess.PIPE, text=True)
    try:
        for _ in range(600):  # the trainer has started once it wrote its call record
            if (tmp_path / "call.json").exists() or proc.poll() is not None:
                break
            time.sleep(0.05)
        assert (tmp_path / "call.json").exists(), "the fake trainer never started"
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=60) == 0
    finally:
        proc.kill()
    assert (tmp_path / "checkpointed").read_text() == str(int(signal.SIGTERM))
    assert "CCMG_CLOUD__GCS_BUCKET is not set" in proc.stderr.read()


def test_entrypoint_without_data_url_explains_and_does_not_train(
    fake_bin: FakeBin, tmp_path: Path
) -> None:
    fake_bin.add_script("cc-motiongen", FAKE_TRAINER.format(python=sys.executable))
    result = fake_bin.run([str(ENTRYPOINT)], FAKE_OUT=str(tmp_path), CCMG_DATA_URL="")
    assert result.returncode == 2 and "CCMG_DATA_URL is not set" in result.stderr
    assert not (tmp_path / "call.json").exists()


def test_image_installs_the_same_pinned_requirements_as_setup() -> None:
    """What CI tests (scripts/setup.sh) is what the container runs, torch aside."""
    setup = SETUP.read_text()
    assert f"-r {RUNTIME_TXT}" in setup and "--no-deps" in setup
    copy = index_of("COPY", rf"^{re.escape(RUNTIME_TXT)} /tmp/{re.escape(RUNTIME_TXT)}$")
    install = index_of("RUN", rf"pip install .*-r /tmp/{re.escape(RUNTIME_TXT)}")
    package = index_of("RUN", r"pip install .*--no-deps .*\.( |$)")
    assert copy < install < package
    pins = (REPO / RUNTIME_TXT).read_text().splitlines()
    assert not [line for line in pins if re.match(r"torch\b", line)], "torch stays out"


def test_image_torch_is_the_cuda_build_of_the_version_setup_installs() -> None:
    args = dict(re.findall(r"^ARG (\w+)=(\S+)$", DOCKERFILE.read_text(), re.MULTILINE))
    (setup_version,) = set(re.findall(r"torch==(\d[\w.]*\w)", SETUP.read_text()))
    assert args["TORCH_VERSION"] == setup_version
    assert re.fullmatch(r"cu\d{3}", args["TORCH_CUDA"])
    at = index_of("RUN", r'"torch==\$\{TORCH_VERSION\}"')
    assert "download.pytorch.org/whl/${TORCH_CUDA}" in instructions()[at][1]


def test_dependency_layers_are_cached_apart_from_the_source() -> None:
    torch = index_of("RUN", r"torch==")
    requirements = index_of("COPY", re.escape(RUNTIME_TXT))
    source = index_of("COPY", r"^src ")
    assert torch < requirements < source
    copies = [args for name, args in instructions()[:source] if name == "COPY"]
    assert all("src" not in args.split()[:-1] for args in copies)


def test_image_has_audio_libraries_and_runs_as_non_root() -> None:
    apt = instructions()[index_of("RUN", r"apt-get install")][1]
    assert "libsndfile1" in apt.split() and "ffmpeg" in apt.split()
    users = [args for name, args in instructions() if name == "USER"]
    assert users and users[-1].split(":")[0] not in ("root", "0")
    assert index_of("USER", ".") > index_of("RUN", r"pip install .*--no-deps")


def test_image_declares_bucket_prefix_data_url_and_run_dir() -> None:
    keys = env_keys()
    expected = {"CCMG_CLOUD__GCS_BUCKET", "CCMG_CLOUD__GCS_PREFIX", "CCMG_DATA_URL"}
    assert expected | {"CCMG_RUN_DIR"} <= keys


def test_deploy_files_name_only_real_settings() -> None:
    """Every CCMG_SECTION__FIELD the deployment sets is a field of the Settings."""
    texts = [p.read_text() for p in (REPO / "deploy").iterdir() if p.is_file()]
    names = set(re.findall(r"CCMG_([A-Z]+)__([A-Z_]+[A-Z])", "\n".join(texts)))
    assert ("CLOUD", "GCS_PREFIX") in names
    for section, field in names:
        model = Settings.model_fields[section.lower()].annotation
        assert field.lower() in model.model_fields, f"CCMG_{section}__{field} is no setting"
    device = [line for line in DOCKERFILE.read_text().splitlines() if "CCMG_DEVICE=" in line]
    assert device and device[0].split("=", 1)[1] in ("auto", "cuda")


def test_wheel_builds_from_exactly_the_files_the_image_copies(tmp_path: Path) -> None:
    """The COPY lines before the package install hold everything the wheel is built from."""
    context = tmp_path / "context"
    package = index_of("RUN", r"pip install .*--no-deps")
    for name, args in instructions()[index_of("WORKDIR", "/tmp/build") : package]:
        if name == "COPY":
            for source in args.split()[:-1]:
                target = context / source
                target.parent.mkdir(parents=True, exist_ok=True)
                copy = shutil.copytree if (REPO / source).is_dir() else shutil.copy2
                copy(REPO / source, target)
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "-q",
            "--no-deps",
            "--no-build-isolation",
            "--no-index",
            "-w",
            str(tmp_path / "dist"),
            str(context),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    (wheel,) = (tmp_path / "dist").glob("cc_motiongen-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "cc_motiongen/cli.py" in names
    entry_points = next(n for n in names if n.endswith("entry_points.txt"))
    assert (
        "cc-motiongen = cc_motiongen.cli:main" in zipfile.ZipFile(wheel).read(entry_points).decode()
    )


def test_build_context_admits_only_what_the_image_copies() -> None:
    rules = [
        line
        for line in (REPO / "deploy" / "Dockerfile.dockerignore").read_text().splitlines()
        if line and not line.startswith("#")
    ]
    assert rules[0] == "*", "the context starts empty and admits files one by one"
    admitted = {rule[1:] for rule in rules if rule.startswith("!")}
    copied = {
        source
        for name, args in instructions()
        if name == "COPY"
        for source in args.split()[:-1]
        if not source.startswith("--")
    }
    assert copied == admitted

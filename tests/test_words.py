"""The repository speaks of itself: no pointer to a text its reader cannot open.

Code, docs and README cite a method by name and authors ("DDIM, Song et al. 2021, eq. 12") or a
document of the repository (``docs/*.md``); never a tracker's issue number, a numbered section of
an outside paper, the design brief or the style guide, and the docs name no folder of one machine.
The scanner (``references``, ``machine_paths``, ``offenders``) is plain functions, checked on
sample sentences and on a small tree in ``tmp_path`` before it is run over the repository.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCANNED = ("src", "docs", "tests", "benchmarks", "scripts", "configs", "README.md")
TEXT_SUFFIXES = {".py", ".md", ".js", ".css", ".html", ".yaml", ".yml", ".toml", ".sh", ".txt"}
THIS_FILE = Path(__file__).resolve()

# Case matters where an ordinary word would match: "style" is a metadata field, ``STYLE`` the
# report page's CSS constant, "by design" plain English.
REFERENCE = re.compile(
    r"\b[Ii]ssues? #?\d+"  # issue 18, Issue 20, issues #3
    r"|\b[Pp]aper (?:sections? )?\d+(?:\.\d+)?"  # paper 9.5, paper section 15, Paper sections 6.2
    r"|\(sections? \d+(?:\.\d+)?\)"  # the paper's protocol (section 15)
    r"|\bDESIGN\b"  # DESIGN section 6, DESIGN.md
    r"|\bSTYLE(?:\.md| point| section| \d)"  # STYLE point 7, STYLE 2, STYLE.md
)
MACHINE_PATH = re.compile(r"(?<![\w.~])/(?:work|root)/")  # /work/runs/..., /root/...


def references(text: str) -> list[str]:
    """Every reference to a text outside the repository in ``text``."""
    return [m.group(0) for m in REFERENCE.finditer(text)]


def machine_paths(text: str) -> list[str]:
    """Every absolute path of one machine in ``text``."""
    return [m.group(0) for m in MACHINE_PATH.finditer(text)]


def scanned_files(root: Path, names: tuple[str, ...] = SCANNED) -> list[Path]:
    """The text files under ``root``'s ``names`` (folders walked, files taken as they are)."""
    files: list[Path] = []
    for name in names:
        path = root / name
        candidates = sorted(path.rglob("*")) if path.is_dir() else [path]
        files += [p for p in candidates if p.is_file() and p.suffix in TEXT_SUFFIXES]
    return [p for p in files if p.resolve() != THIS_FILE]


def offenders(root: Path, names: tuple[str, ...] = SCANNED) -> list[str]:
    """``path:line: what`` for every reference anywhere, and every machine path in the docs."""
    found: list[str] = []
    for path in scanned_files(root, names):
        rel = path.relative_to(root)
        in_docs = rel.parts[0] == "docs" or rel.name == "README.md"
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            hits = references(line) + (machine_paths(line) if in_docs else [])
            found += [f"{rel}:{number}: {hit!r} in {line.strip()!r}" for hit in hits]
    return found


@pytest.mark.parametrize(
    "sentence",
    [
        "The dance player (cc_motiongen/report/player.py, issue 18 part 5).",
        "Issue 20, `data.cache: auto` by default",
        "resampled to the motion frames (paper 11.2)",
        "the way paper section 15 asks",
        "Paper sections 6.2-6.4 (conditioning)",
        "# Evaluation: the paper's protocol (section 15)",
        "What a training run reports (DESIGN section 6)",
        "read the brief in DESIGN.md",
        "The configuration sections (STYLE point 7)",
        "never an attribute (STYLE 2)",
        "as STYLE.md asks",
    ],
)
def test_every_kind_of_outside_reference_is_caught(sentence: str) -> None:
    assert references(sentence), sentence


@pytest.mark.parametrize(
    "sentence",
    [
        "DDIM (Song et al. 2021, eq. 12) with `sampling.eta`",
        "classifier-free guidance (Ho & Salimans 2022)",
        "the research protocol (docs/evaluation.md)",
        "style: Text | None = None  # the track's style",
        'STYLE = """',
        "from cc_motiongen.report.page import STYLE, _cell",
        "the corpus dances off the beat by design",
        "a section of 8 bars; the 3 sections of a song",
    ],
)
def test_a_citation_or_an_ordinary_word_is_not_a_reference(sentence: str) -> None:
    assert references(sentence) == []


def test_machine_paths_are_caught_and_relative_ones_are_not() -> None:
    assert machine_paths("--music /work/shared/data/music") == ["/work/"]
    assert machine_paths("cache in `/root/.cache`") == ["/root/"]
    assert machine_paths("--music ../shared/data/music, --out runs/context-run") == []
    assert machine_paths("`CCMG_RUN_DIR` (default `/home/ccmg/run`, inside the container)") == []


def test_the_scanner_reports_file_and_line_and_keeps_paths_to_the_docs(tmp_path: Path) -> None:
    (tmp_path / "src").mkdir()
    (tmp_path / "docs").mkdir()
    (tmp_path / "src" / "clean.py").write_text('"""Guidance (Ho & Salimans 2022)."""\n')
    (tmp_path / "src" / "ref.py").write_text('"""The clamp.\n\nSee paper 9.5."""\n')
    (tmp_path / "src" / "path.py").write_text('DATA = "/work/shared/data"\n')
    (tmp_path / "src" / "weights.npz").write_bytes(b"issue 18")
    (tmp_path / "docs" / "run.md").write_text("# Run\n\n    train --data /work/runs/corpus\n")
    (tmp_path / "README.md").write_text("Built for issue 29.\n")

    found = offenders(tmp_path, ("src", "docs", "README.md"))

    assert found == [
        "src/ref.py:3: 'paper 9.5' in 'See paper 9.5.\"\"\"'",
        "docs/run.md:3: '/work/' in 'train --data /work/runs/corpus'",
        "README.md:1: 'issue 29' in 'Built for issue 29.'",
    ]


def test_the_repository_cites_only_what_a_reader_can_open() -> None:
    files = scanned_files(ROOT)
    assert any(p.name == "README.md" for p in files) and any(p.suffix == ".py" for p in files)
    found = offenders(ROOT)
    assert found == [], "cite a method by name and authors, or a doc of docs/:\n" + "\n".join(found)

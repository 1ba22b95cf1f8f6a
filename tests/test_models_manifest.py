"""The committed models and their manifest agree.

docs/results/models/manifest.toml lists every file under docs/results/models/ with its size,
its sha256 and the command that made its run (docs/results/models/MANIFEST.md). These tests
check both ways: every file in the folder is listed with the right size and hash, and every
listed file is there.
"""

from __future__ import annotations

import hashlib
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "docs" / "results" / "models"
MANIFEST = MODELS / "manifest.toml"
# The manifest's own files: what they describe is the rest of the folder.
OWN = {"manifest.toml", "MANIFEST.md"}


def manifest() -> dict[str, dict[str, object]]:
    """Every listed file by its path under docs/results/models/."""
    runs = tomllib.loads(MANIFEST.read_text(encoding="utf-8"))["run"]
    listed: dict[str, dict[str, object]] = {}
    for run in runs:
        for entry in run["file"]:
            path = f"{run['folder']}/{entry['path']}"
            assert path not in listed, f"{path} is listed twice"
            listed[path] = entry
    return listed


def on_disk() -> set[str]:
    """Every file under docs/results/models/ but the manifest's own."""
    files = {p.relative_to(MODELS).as_posix() for p in MODELS.rglob("*") if p.is_file()}
    return files - OWN


def test_every_file_is_listed_and_every_listed_file_exists() -> None:
    listed, present = set(manifest()), on_disk()
    assert sorted(present - listed) == [], "files missing from manifest.toml"
    assert sorted(listed - present) == [], "manifest.toml lists files that are not there"


def test_every_listed_file_has_its_size_and_sha256() -> None:
    wrong = []
    for path, entry in manifest().items():
        data = (MODELS / path).read_bytes()
        if len(data) != entry["bytes"] or hashlib.sha256(data).hexdigest() != entry["sha256"]:
            wrong.append(path)
    assert wrong == [], "size or sha256 differs from manifest.toml"


@pytest.mark.parametrize("key", ["folder", "command", "source"])
def test_every_run_names_its_folder_command_and_source(key: str) -> None:
    runs = tomllib.loads(MANIFEST.read_text(encoding="utf-8"))["run"]
    assert all(isinstance(run.get(key), str) and run[key] for run in runs)
    if key == "folder":
        folders = [run["folder"] for run in runs]
        assert len(folders) == len(set(folders))
        assert sorted(folders) == sorted(p.name for p in MODELS.iterdir() if p.is_dir())
    if key == "source":  # the notebook entry the command was copied from
        assert all((ROOT / run["source"]).is_file() for run in runs)

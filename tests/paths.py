"""Where the shared real data live: ../shared/thesis-demos beside the repository."""

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def thesis_demos() -> Path:
    p = REPO.parent / "shared" / "thesis-demos"
    if not (p / "README.md").exists():
        pytest.fail(f"the shared thesis demonstrations are missing: expected them at {p}")
    return p

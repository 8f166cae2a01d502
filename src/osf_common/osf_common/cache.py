"""Where artefacts (datasets, trained weights) live: one folder for every package."""

from __future__ import annotations

import os
from pathlib import Path


def default_cache_dir() -> Path:
    """$OSF_PUSH_CACHE, else ~/.cache/osf-push: never inside the repository, never in git."""
    return Path(os.environ.get("OSF_PUSH_CACHE", Path.home() / ".cache" / "osf-push"))

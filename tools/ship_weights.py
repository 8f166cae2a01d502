"""Copy trained models from the cache into src/osf_bringup/weights and write its MANIFEST.json.

The shipped models are what a first ``make demo`` uses instead of training (see
``osf_bringup.weights``). Each entry records the command that remakes the file, the commit the
folder was written at, the file's own training report and its SHA-256.
Usage: source tools/env.sh && python tools/ship_weights.py --kiloosf full --dynamics full
       [--objects 003_cracker_box ...]
"""

from __future__ import annotations

import argparse
import datetime
import shutil
import subprocess
import sys
from pathlib import Path

import torch

from osf_bringup.weights import MANIFEST, ShippedModel, sha256
from osf_common.atomic import atomic_write_json
from osf_common.cache import default_cache_dir
from osf_common.task import TASK_OBJECTS

REPO = Path(__file__).resolve().parents[1]
WEIGHTS = REPO / "src" / "osf_bringup" / "weights"


def entry(model: ShippedModel, path: Path, command: str, commit: str) -> dict:
    model.check(path)
    doc = torch.load(path, map_location="cpu", weights_only=True)
    shutil.copyfile(path, WEIGHTS / model.file)
    return {"file": model.file, "kind": model.kind, "object": model.object,
            "preset": model.preset, "sha256": sha256(WEIGHTS / model.file),
            "bytes": (WEIGHTS / model.file).stat().st_size, "format": doc["format"],
            "version": doc["version"], "command": command, "shipped_at_commit": commit,
            "report": doc.get("report", {})}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objects", nargs="+", default=list(TASK_OBJECTS))
    p.add_argument("--kiloosf", default="full", help="preset of the KiloOSF models")
    p.add_argument("--dynamics", default="full", help="preset of the dynamics")
    p.add_argument("--seed", type=int, default=0, help="the seed they were trained with")
    args = p.parse_args(argv)
    cache = default_cache_dir()
    commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True,
                            text=True, check=True).stdout.strip()
    WEIGHTS.mkdir(parents=True, exist_ok=True)
    for old in WEIGHTS.glob("*.pt"):
        old.unlink()
    models = []
    for name in args.objects:
        m = ShippedModel(f"{name}.{args.kiloosf}.kiloosf.pt", "kiloosf", args.kiloosf, "", name)
        models.append(entry(m, m.cache_path(cache),
                            f"train_kiloosf --object {name} --preset {args.kiloosf} "
                            f"--seed {args.seed}", commit))
    m = ShippedModel(f"propnet.{args.dynamics}.pt", "dynamics", args.dynamics, "")
    models.append(entry(m, m.cache_path(cache),
                        f"train_dynamics --preset {args.dynamics} --seed {args.seed}", commit))
    atomic_write_json(WEIGHTS / MANIFEST, {
        "about": "Models trained by this project's own scripts, shipped so that a first make "
                 "demo need not train (osf_bringup.weights); remade by each entry's command, "
                 "then tools/ship_weights.py.",
        "written": datetime.date.today().isoformat(),
        "models": models})
    for m in models:
        print(f"{m['file']}: {m['bytes'] / 1e6:.1f} MB, {m['sha256'][:12]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

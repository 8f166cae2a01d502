"""What every benchmark records beside its figures: the command, the machine, the threads."""

from __future__ import annotations

import hashlib
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

from osf_common.atomic import atomic_write_json

RESULTS = Path(__file__).resolve().parent / "results"
REPO = Path(__file__).resolve().parents[1]


def code_digest(files) -> str:
    """Of the named files (paths and contents), to key a benchmark's saved records: records
    made by other code are never reused."""
    h = hashlib.sha1()
    for path in sorted(Path(f).resolve() for f in files):
        h.update(str(path.relative_to(REPO)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:12]


def settings_key(settings: dict) -> str:
    """The folder name of a benchmark's saved records for these settings (code, models, ...)."""
    return hashlib.sha1(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:12]


def file_digest(path) -> str:
    return hashlib.sha1(Path(path).read_bytes()).hexdigest()[:12]


def machine() -> dict:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = None
    try:
        mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    except (ValueError, OSError):
        pass
    threads = {}
    try:
        import torch

        threads["torch"] = torch.get_num_threads()
    except ImportError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "memory_gib": round(mem, 1) if mem else None,
            "python": platform.python_version(), "threads": threads}


def median_time(fn, repeats: int, warmup: int = 1) -> float:
    """Median wall time of ``fn()`` in seconds over ``repeats`` runs."""
    return statistics.median(alternating_times({"fn": fn}, repeats, warmup)["fn"])


def alternating_times(fns: dict, repeats: int, warmup: int = 1) -> dict:
    """Wall times (s) of several ``fns`` (name -> callable) run in turn, ``repeats`` rounds:
    each round times every one of them, so a slow spell of this noisy machine falls on all.
    Returns name -> list of times, one per round."""
    for _ in range(warmup):
        for fn in fns.values():
            fn()
    times = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            t = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t)
    return times


def standard_error(values) -> float:
    """Of the mean; NaN for fewer than two values."""
    a = [float(v) for v in values]
    return statistics.stdev(a) / len(a) ** 0.5 if len(a) > 1 else float("nan")


def write_results(area: str, figures: dict, notes: dict | None = None) -> Path:
    RESULTS.mkdir(parents=True, exist_ok=True)
    out = RESULTS / f"{area}.json"
    doc = {"benchmark": area, "figures": figures, "notes": notes or {},
           "command": " ".join([Path(sys.executable).name, *sys.argv]),
           "machine": machine(), "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    atomic_write_json(out, doc)
    print(json.dumps(doc["figures"], indent=2))
    return out

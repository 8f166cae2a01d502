"""The renderer's and the planner's processes keep freed memory instead of faulting it in again."""

import subprocess
import sys
import textwrap

import pytest

CHURN = textwrap.dedent("""
    import resource, sys
    import torch
    if sys.argv[1] != "default":
        import importlib
        importlib.import_module(sys.argv[1])

    def churn():  # like a render: many temporaries alive at once, then all freed
        live = [torch.ones(250_000) for _ in range(100)]   # 100 x 1 MB
        live.append(torch.ones(2_500_000))                 # and one of 10 MB
        del live

    churn()
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(5):
        churn()
    print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
""")


def _faults(mode: str) -> int:
    out = subprocess.run([sys.executable, "-c", CHURN, mode], capture_output=True, text=True,
                         check=True, timeout=120)
    return int(out.stdout.split()[-1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's allocator")
def test_freed_memory_is_kept_for_the_next_call():
    """5 rounds of 110 MB made and freed: by default the heap's top goes back to the kernel and
    each round faults much of it in again (some 11 thousand pages a round); after importing the
    renderer's or the planner's package, the memory is kept and reused."""
    assert _faults("default") > 5 * 5000
    for package in ("osf_perception.kiloosf", "osf_planner"):
        assert _faults(package) < 5 * 2000, package

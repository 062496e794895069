"""The allocator thresholds: freed frame-sized arrays are reused instead of faulted in again."""

import subprocess
import sys

import pytest

CHURN = """
import resource, sys
import numpy as np
if sys.argv[1] == "keep":
    from conmax3d.parallel.allocator import keep_freed_memory
    assert keep_freed_memory()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(200):  # what a frame does: a few MB allocated, touched, freed
    a = np.ones((378, 504, 3), np.float32)
    b = a * 2.0
    del a, b
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def _faults(mode: str) -> int:
    out = subprocess.run(
        [sys.executable, "-c", CHURN, mode], capture_output=True, text=True, check=True
    )
    return int(out.stdout.strip())


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_freed_arrays_are_reused_instead_of_faulted_in_again():
    default, kept = _faults("default"), _faults("keep")
    # 200 rounds of two 2.3 MB arrays: about 230,000 faults with the default thresholds
    assert default > 50_000
    assert kept < default / 20


def test_it_is_idempotent():
    from conmax3d.parallel.allocator import keep_freed_memory

    assert keep_freed_memory() == keep_freed_memory()

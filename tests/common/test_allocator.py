"""services.common.allocator: a process that retains freed memory does not fault the next frame's
large arrays in again (each case in a fresh interpreter: the thresholds are process-wide)."""

from __future__ import annotations

import json
import platform
import subprocess
import sys

import pytest

# a "frame": allocate and touch (zero) 40 MB through malloc (above glibc's largest dynamic mmap
# threshold, 32 MB), free it, then the same again; the second round's page faults
_PROBE = """
import json, resource, sys
from services.common.allocator import retain_freed_memory
ok = retain_freed_memory() if sys.argv[1] == "on" else None
a = bytearray(40 << 20); del a
f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
a = bytearray(40 << 20); del a
print(json.dumps({"set": ok, "faults": resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0}))
"""


def _probe(mode: str) -> dict:
    out = subprocess.run([sys.executable, "-c", _PROBE, mode], capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


@pytest.mark.skipif(platform.system() != "Linux" or platform.libc_ver()[0] != "glibc",
                    reason="mallopt thresholds are glibc's; other C libraries are left as they are")
def test_freed_frames_are_reused_without_page_faults():
    off, on = _probe("off"), _probe("on")
    assert on["set"] is True
    assert off["faults"] > 5000  # 40 MB is 10 240 pages: glibc unmapped the first block
    assert on["faults"] < 100

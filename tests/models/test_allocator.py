"""The allocator's thresholds: a pass of the network reuses freed memory instead of faulting in
fresh pages (the kernel's own count of minor page faults, each in a fresh process: a process
whose heap already holds large free chunks serves the tensors from them whatever the
thresholds)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from hybrid_drive.models import allocator

#: Minor page faults per three-view pass of the committed network, in a fresh process, with
#: glibc's starting 128 KiB thresholds ("starting") or with :func:`keep_freed_memory`'s.
_FAULTS_PER_PASS = """
import ctypes, resource, sys
import numpy as np
import hybrid_drive.models.perception_cnn as pc
from hybrid_drive.models import allocator
if sys.argv[1] == "starting":
    pc.keep_freed_memory = lambda: False
    libc = ctypes.CDLL("libc.so.6")
    libc.mallopt(allocator._M_MMAP_THRESHOLD, 128 << 10)
    libc.mallopt(allocator._M_TRIM_THRESHOLD, 128 << 10)
model = pc.load_perception()
images = np.random.default_rng(0).integers(0, 256, (3, 240, 320, 3), dtype=np.uint8)
for _ in range(3):
    model.outputs(images)
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(10):
    model.outputs(images)
print((resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 10)
"""


def _faults_per_pass(thresholds: str) -> float:
    out = subprocess.run([sys.executable, "-c", _FAULTS_PER_PASS, thresholds], check=True,
                         capture_output=True, text=True)
    return float(out.stdout.split()[-1])


def test_a_pass_of_the_network_faults_in_few_fresh_pages():
    if not allocator.keep_freed_memory():
        pytest.skip("not glibc, or the user set the malloc thresholds")
    starting, raised = _faults_per_pass("starting"), _faults_per_pass("raised")
    assert starting > 500  # every activation a fresh mapping
    assert raised < min(100.0, starting / 10)


def test_thresholds_the_user_set_are_left_alone(monkeypatch):
    monkeypatch.setattr(allocator, "_done", False)
    monkeypatch.setenv("GLIBC_TUNABLES", "glibc.malloc.trim_threshold=1048576")
    assert not allocator.keep_freed_memory()
    assert not allocator._done

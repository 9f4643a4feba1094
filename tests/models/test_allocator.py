"""The allocator's thresholds: a tick of the network reuses freed memory instead of faulting
in fresh pages (the kernel's own count of minor page faults)."""

from __future__ import annotations

import ctypes
import resource

import numpy as np
import pytest

from hybrid_drive.models import allocator
from hybrid_drive.models.perception_cnn import load_perception


def _faults_per_pass(model, images: np.ndarray, passes: int = 10) -> float:
    for _ in range(3):
        model.outputs(images)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(passes):
        model.outputs(images)
    return (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / passes


def test_a_pass_of_the_network_faults_in_no_fresh_pages():
    model = load_perception()  # raises the thresholds
    if not allocator.keep_freed_memory():
        pytest.skip("not glibc, or the user set the malloc thresholds")
    images = np.random.default_rng(0).integers(0, 256, (3, 240, 320, 3), dtype=np.uint8)
    libc = ctypes.CDLL("libc.so.6")
    try:
        # glibc's starting thresholds (128 KiB): every activation is a fresh mapping
        libc.mallopt(allocator._M_MMAP_THRESHOLD, 128 << 10)
        libc.mallopt(allocator._M_TRIM_THRESHOLD, 128 << 10)
        mapped = _faults_per_pass(model, images)
    finally:
        libc.mallopt(allocator._M_MMAP_THRESHOLD, allocator.MMAP_THRESHOLD_BYTES)
        libc.mallopt(allocator._M_TRIM_THRESHOLD, allocator.TRIM_THRESHOLD_BYTES)
    kept = _faults_per_pass(model, images)
    assert mapped > 100
    assert kept < 10


def test_thresholds_the_user_set_are_left_alone(monkeypatch):
    monkeypatch.setattr(allocator, "_done", False)
    monkeypatch.setenv("GLIBC_TUNABLES", "glibc.malloc.trim_threshold=1048576")
    assert not allocator.keep_freed_memory()
    assert not allocator._done

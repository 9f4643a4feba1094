"""The C allocator's thresholds for a process that runs the perception network every tick.

glibc's ``malloc`` serves a request above its mmap threshold from a fresh memory mapping and
hands the free memory at the top of its heap back to the kernel above its trim threshold; both
start at 128 KiB and move only after a mapping is freed. A tick's tensors (the network's
activations and its input, 0.1-1 MB each) and the rendered images are then mapped and given back
again and again, and each of their pages faults when it is first written: several hundred minor
page faults per forward pass of the three views, which cost more time than most of the network's
small layers. glibc raises the thresholds itself after freeing a mapping, so how often a pass
faults depends on what the process allocated before. PyTorch's CPU performance guide recommends
an allocator that keeps freed memory (jemalloc, tcmalloc) for this; raising the two thresholds
with ``mallopt`` does the same with the C library already in use, and changes no result.

:func:`keep_freed_memory` is called by :class:`~.perception_cnn.PerceptionModel`, so that
every process that reads the cameras (``simulate --perception cnn``, the car-side
``Pipeline``, the bench, a sweep's workers) gets it. The cost is at most
:data:`TRIM_THRESHOLD_BYTES` of freed memory kept per process.
"""

from __future__ import annotations

import ctypes
import os
import platform

#: Requests up to this size come from the heap, not from a mapping of their own [bytes]:
#: the largest that glibc's own adjustment reaches on a 64-bit machine. A tick's largest
#: tensor is about 1 MB, a batch of 32 images' activations up to 10 MB (a 4 MiB threshold
#: left those mapped, and the batch ran up to 15 % slower than with glibc's defaults).
MMAP_THRESHOLD_BYTES = 32 << 20
#: Free memory at the heap's top kept for the next pass rather than given back [bytes]
#: (twice the mmap threshold, as glibc's adjustment sets it).
TRIM_THRESHOLD_BYTES = 64 << 20
#: ``mallopt`` parameters of glibc's ``<malloc.h>``.
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3

_done = False


def keep_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds (:data:`MMAP_THRESHOLD_BYTES`,
    :data:`TRIM_THRESHOLD_BYTES`) once per process.

    Returns
    -------
    bool
        Whether the thresholds are set now: False where the C library is not glibc, or where
        the user set them already (``GLIBC_TUNABLES`` with ``glibc.malloc``, or
        ``MALLOC_MMAP_THRESHOLD_`` / ``MALLOC_TRIM_THRESHOLD_``), which is left as it is.
    """
    global _done
    if _done:
        return True
    if platform.libc_ver()[0] != "glibc":
        return False
    if ("glibc.malloc" in os.environ.get("GLIBC_TUNABLES", "")
            or "MALLOC_MMAP_THRESHOLD_" in os.environ or "MALLOC_TRIM_THRESHOLD_" in os.environ):
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    _done = bool(libc.mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)) and bool(
        libc.mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES))
    return _done

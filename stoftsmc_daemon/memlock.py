"""Lock in RAM the pages this process has touched, and from then on each page when first touched.

``mlockall(MCL_CURRENT | MCL_ONFAULT)`` marks every current mapping locked: the pages touched so
far are held, the rest are held once touched, and ``VmLck`` counts every mapping in full (1.1 GB in
the daemon: numba's LLVM library alone maps ~156 MB it only needs to compile or load kernels). A
process that has already run its warm-up knows what its loop touches: the pages present now. So
:func:`lock_touched` reads ``/proc/self/pagemap`` (bit 63: present, bit 62: swapped; an
unprivileged process may read its own, the frame numbers then read as 0), merges each mapping's
present pages into runs (gaps of at most ``gap`` pages are locked with them, so the kernel splits
few mappings: ``vm.max_map_count`` is 65530 by default) and locks each run with
``mlock2(MLOCK_ONFAULT)``; then ``mlockall(MCL_FUTURE | MCL_ONFAULT)`` locks what later mappings
touch. Without a readable pagemap it falls back to ``mlockall(MCL_CURRENT | MCL_FUTURE |
MCL_ONFAULT)``. :func:`forget` first drops the pages of libraries the loop never runs.

Never raises for lack of permission: returns warning lines.
"""

from __future__ import annotations

import ctypes
import errno
import os

import numpy as np

MCL_CURRENT, MCL_FUTURE, MCL_ONFAULT = 1, 2, 4   # <sys/mman.h>; MCL_ONFAULT since Linux 4.4
MLOCK_ONFAULT = 1                                # mlock2(2) flag, Linux 4.4
MADV_DONTNEED = 4
PAGE = os.sysconf("SC_PAGE_SIZE")
GAP_PAGES = 16            # a hole this small between touched pages is locked with them
_PRESENT_OR_SWAPPED = np.uint64(3 << 62)
_PRESENT_FILE = np.uint64(1 << 63 | 1 << 61)   # present, and the file's page (not a private copy)
# the kernel's own mappings: not lockable (vsyscall lies outside the process's mappings: ENOMEM)
_SPECIAL = ("[vvar]", "[vvar_vclock]", "[vsyscall]", "[vdso]")
_CHUNK = 1 << 16          # pagemap entries read at once (512 KB)

_libc = ctypes.CDLL(None, use_errno=True)
_SYS_MLOCK2 = {"x86_64": 325, "aarch64": 284}.get(os.uname().machine)


def runs(present: np.ndarray, gap: int = GAP_PAGES) -> list[tuple[int, int]]:
    """(first page, page count) of each run of True in ``present``, runs ``gap`` or fewer pages apart merged."""
    idx = np.flatnonzero(present)
    if idx.size == 0:
        return []
    cut = np.flatnonzero(np.diff(idx) > gap + 1)       # a hole of more than ``gap`` pages ends a run
    first = idx[np.concatenate(([0], cut + 1))]
    last = idx[np.concatenate((cut, [idx.size - 1]))]
    return [(int(a), int(b - a + 1)) for a, b in zip(first, last)]


def lockable_mappings(maps: str) -> list[tuple[int, int]]:
    """(start, end) of each mapping in /proc/PID/maps text that a page of could be touched and locked."""
    out = []
    for line in maps.splitlines():
        f = line.split(maxsplit=5)
        if len(f) < 5 or f[1].startswith("---") or (len(f) == 6 and f[5].strip() in _SPECIAL):
            continue            # PROT_NONE (guard pages, reservations) cannot be touched
        a, b = f[0].split("-")
        out.append((int(a, 16), int(b, 16)))
    return out


def touched_ranges(gap: int = GAP_PAGES) -> list[tuple[int, int]]:
    """(address, length) of the runs of this process's present pages. Raises OSError if pagemap is unreadable."""
    with open("/proc/self/maps") as fh:
        maps = lockable_mappings(fh.read())
    out = []
    fd = os.open("/proc/self/pagemap", os.O_RDONLY)
    try:
        for start, end in maps:
            p0, n = start // PAGE, (end - start) // PAGE
            parts = []
            for off in range(0, n, _CHUNK):
                m = min(_CHUNK, n - off)
                raw = os.pread(fd, 8 * m, 8 * (p0 + off))
                parts.append(np.frombuffer(raw, dtype=np.uint64) & _PRESENT_OR_SWAPPED != 0)
            if not parts:
                continue
            out.extend((start + a * PAGE, k * PAGE) for a, k in runs(np.concatenate(parts), gap))
    finally:
        os.close(fd)
    return out


def forget(names: tuple[str, ...]) -> int:
    """[non-RT] Drop this process's unmodified pages of the read-only mappings of files whose path holds
    one of ``names`` (libraries used only at start-up): neither resident in it nor locked by :func:`lock_touched`.

    Only pages pagemap reports as the file's own (bit 61) go: ``MADV_DONTNEED`` just unmaps those (a
    later access maps them back from the file with a page fault). A page the process changed is its
    own copy, which ``MADV_DONTNEED`` would discard: writable mappings are left alone, and so are the
    copied pages of read-only ones (RELRO: relocated by the dynamic linker, then made read-only).
    Returns the bytes dropped; an unreadable /proc or a refused madvise drops nothing.
    """
    dropped = 0
    try:
        with open("/proc/self/maps") as fh:
            lines = fh.read().splitlines()
        fd = os.open("/proc/self/pagemap", os.O_RDONLY)
    except OSError:
        return 0
    try:
        for line in lines:
            f = line.split(maxsplit=5)
            if len(f) < 6 or "w" in f[1] or not any(n in f[5] for n in names):
                continue
            a, b = (int(x, 16) for x in f[0].split("-"))
            e = np.frombuffer(os.pread(fd, 8 * ((b - a) // PAGE), 8 * (a // PAGE)), dtype=np.uint64)
            for p, n in runs((e & _PRESENT_FILE) == _PRESENT_FILE, 0):
                if _libc.madvise(ctypes.c_void_p(a + p * PAGE), ctypes.c_size_t(n * PAGE), MADV_DONTNEED) == 0:
                    dropped += n * PAGE
    except OSError:
        pass
    finally:
        os.close(fd)
    return dropped


def _mlock_onfault(addr: int, length: int) -> int:
    """mlock2(MLOCK_ONFAULT) (mlock on a kernel without it): 0, or the errno."""
    if _SYS_MLOCK2 is not None:
        if _libc.syscall(ctypes.c_long(_SYS_MLOCK2), ctypes.c_void_p(addr), ctypes.c_size_t(length),
                         ctypes.c_int(MLOCK_ONFAULT)) == 0:
            return 0
        e = ctypes.get_errno()
        if e not in (errno.ENOSYS, errno.EINVAL):     # those: a kernel before 4.4
            return e
    return 0 if _libc.mlock(ctypes.c_void_p(addr), ctypes.c_size_t(length)) == 0 else ctypes.get_errno()


def lock_touched(gap: int = GAP_PAGES) -> list[str]:
    """[non-RT] Lock the pages present now and, from now on, each page of a new mapping when touched."""
    hint = "page faults may stall ticks (raise LimitMEMLOCK / ulimit -l)"
    try:
        ranges = touched_ranges(gap)
    except OSError as exc:      # no pagemap (an old or locked-down kernel): every mapping, locked as touched
        if _libc.mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT) == 0 or \
                _libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
            return [f"/proc/self/pagemap unreadable ({exc.strerror}): every mapping locked (VmLck counts them all)"]
        return [f"mlockall refused ({os.strerror(ctypes.get_errno())}); {hint}"]
    for addr, length in ranges:
        e = _mlock_onfault(addr, length)
        if e:
            # and no MCL_FUTURE: past the limit, every later mmap and brk would fail instead
            return [f"mlock refused ({os.strerror(e)}); {hint}"]
    if _libc.mlockall(MCL_FUTURE | MCL_ONFAULT) != 0 and _libc.mlockall(MCL_FUTURE) != 0:
        return [f"mlockall(MCL_FUTURE) refused ({os.strerror(ctypes.get_errno())}); new mappings are not locked"]
    return []

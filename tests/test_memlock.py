"""memlock: which pages are locked (runs of present pages, lockable mappings), and the locks the kernel then holds."""

from __future__ import annotations

import ctypes
import errno
import mmap
import os
import resource

import numpy as np
import pytest

from stoftsmc_daemon import memlock

T, F = True, False
PAGE = mmap.PAGESIZE


@pytest.mark.parametrize("bits, gap, expected", [
    ([], 0, []),
    ([F, F, F], 0, []),
    ([T], 0, [(0, 1)]),
    ([T, T, F, T], 0, [(0, 2), (3, 1)]),
    ([T, T, F, T], 1, [(0, 4)]),                       # a 1-page hole, gap 1: locked with its neighbours
    ([F, F, T, F, F, F, T, T], 2, [(2, 1), (6, 2)]),   # a 3-page hole is more than gap 2
    ([F, F, T, F, F, F, T, T], 3, [(2, 6)]),
    ([T, F, F, T, F, F, F, F, T, F], 2, [(0, 4), (8, 1)]),
])
def test_runs_of_present_pages(bits, gap, expected):
    assert memlock.runs(np.array(bits, dtype=bool), gap) == expected


def test_lockable_mappings_skip_prot_none_and_the_kernels_own():
    maps = "\n".join([
        "7f0000000000-7f0000002000 r-xp 00000000 fe:00 12 /usr/lib/libc.so.6",
        "7f0000002000-7f0000003000 ---p 00002000 fe:00 12 /usr/lib/libc.so.6",
        "7f0000010000-7f0000014000 rw-p 00000000 00:00 0",
        "7ffd00000000-7ffd00002000 r--p 00000000 00:00 0                          [vvar]",
        "7ffd00002000-7ffd00004000 r-xp 00000000 00:00 0                          [vdso]",
        "ffffffffff600000-ffffffffff601000 --xp 00000000 00:00 0                  [vsyscall]",
        "55d000000000-55d000021000 rw-p 00000000 00:00 0                          [heap]",
    ])
    assert memlock.lockable_mappings(maps) == [
        (0x7f0000000000, 0x7f0000002000), (0x7f0000010000, 0x7f0000014000), (0x55d000000000, 0x55d000021000)]


def _vmas(lo: int, hi: int) -> list[dict]:
    """The /proc/self/smaps entries overlapping [lo, hi): start, end, Rss and Locked (kB), VmFlags."""
    out: list[dict] = []
    with open("/proc/self/smaps") as fh:
        for line in fh:
            head = line.split()[0]
            if "-" in head and not head.endswith(":"):
                a, b = (int(x, 16) for x in head.split("-"))
                cur: dict = {"start": a, "end": b}
                if a < hi and b > lo:
                    out.append(cur)
            elif head in ("Rss:", "Locked:"):
                cur[head[:-1]] = int(line.split()[1])
            elif head == "VmFlags:":
                cur["flags"] = line.split()[1:]
    return out


def _can_lock_everything_touched() -> str | None:
    """None, or why this process may not lock its touched pages (the one cause the test skips on)."""
    with open("/proc/self/status") as fh:
        cap_eff = int(next(ln for ln in fh if ln.startswith("CapEff:")).split()[1], 16)
    soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    need = sum(n for _, n in memlock.touched_ranges())
    if cap_eff & (1 << 14) or soft == resource.RLIM_INFINITY or soft >= 2 * need:   # 14: CAP_IPC_LOCK
        return None
    return f"RLIMIT_MEMLOCK {soft >> 20} MB is below twice this process's touched pages ({need >> 20} MB) " \
           "and it lacks CAP_IPC_LOCK"


_libc = ctypes.CDLL(None, use_errno=True)
_libc.mmap.restype = ctypes.c_void_p
_libc.mmap.argtypes = (ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_long)
_libc.munmap.argtypes = (ctypes.c_void_p, ctypes.c_size_t)
_libc.mprotect.argtypes = (ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int)


def _anon(size: int, prot: int) -> int:
    addr = _libc.mmap(None, size, prot, mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS, -1, 0)
    assert addr not in (None, ctypes.c_void_p(-1).value), os.strerror(ctypes.get_errno())
    return addr


def test_touched_pages_are_locked_and_untouched_mappings_are_not():
    why = _can_lock_everything_touched()
    if why:
        pytest.skip(why)
    tn, un = 64 * PAGE, 256 * PAGE
    ta = _anon(tn, mmap.PROT_READ | mmap.PROT_WRITE)
    ua = _anon(un, mmap.PROT_READ)            # other flags: never merged into one mapping with the first
    try:
        ctypes.memset(ta, 1, tn)              # every page of the first touched, none of the second
        assert memlock.lock_touched() == []
        t = _vmas(ta, ta + tn)
        assert t and all("lo" in v["flags"] for v in t), t
        assert sum(v["Rss"] for v in t) >= tn // 1024
        assert sum(v["Locked"] for v in t) == sum(v["Rss"] for v in t)
        u = _vmas(ua, ua + un)
        assert u and all("lo" not in v["flags"] and v["Locked"] == 0 and v["Rss"] == 0 for v in u), u
        # MCL_FUTURE: a mapping made from now on is locked too (a page of it as it is touched)
        na = _anon(PAGE, mmap.PROT_READ | mmap.PROT_WRITE)
        ctypes.memset(na, 1, PAGE)
        n = _vmas(na, na + PAGE)
        assert all("lo" in v["flags"] for v in n) and sum(v["Locked"] for v in n) >= PAGE // 1024, n
        _libc.munmap(na, PAGE)
    finally:
        memlock._libc.munlockall()            # and MCL_FUTURE off: the rest of the session runs unlocked
        _libc.munmap(ta, tn)
        _libc.munmap(ua, un)


def test_forget_drops_the_files_own_pages_and_keeps_the_changed_ones(tmp_path):
    path = tmp_path / "startup-only.bin"
    data = bytes(range(256)) * (16 * PAGE // 256)
    path.write_bytes(data)
    with open(path, "rb") as fh:
        ro = mmap.mmap(fh.fileno(), len(data), prot=mmap.PROT_READ)
        cp = mmap.mmap(fh.fileno(), len(data), flags=mmap.MAP_PRIVATE, prot=mmap.PROT_READ | mmap.PROT_WRITE)
    try:
        assert ro[:] == data
        cp[5] = 0xEE                          # a private copy of page 0 ...
        c = ctypes.c_char.from_buffer(cp)
        assert _libc.mprotect(ctypes.addressof(c), len(data), mmap.PROT_READ) == 0   # ... made read-only (RELRO)
        del c
        before = _rss_of(str(path))
        assert before["r--s"] >= len(data) // 1024 and before["r--p"] >= PAGE // 1024
        assert memlock.forget((path.name,)) >= len(data)
        after = _rss_of(str(path))
        assert after["r--s"] == 0 and after["r--p"] == PAGE // 1024    # only the copy left
        assert ro[:] == data and cp[5] == 0xEE and cp[6:PAGE] == data[6:PAGE]
    finally:
        ro.close()
        cp.close()


def _rss_of(path: str) -> dict[str, int]:
    """Rss (kB) of this process's mappings of ``path``, by permissions."""
    out: dict[str, int] = {}
    perm = None
    with open("/proc/self/smaps") as fh:
        for line in fh:
            f = line.split()
            if "-" in f[0] and not f[0].endswith(":"):
                perm = f[1] if len(f) >= 6 and f[5] == path else None
            elif f[0] == "Rss:" and perm is not None:
                out[perm] = out.get(perm, 0) + int(f[1])
    return out


def _record_mlockall(monkeypatch) -> list[int]:
    """memlock's libc replaced by one whose mlockall succeeds and records its flags."""
    calls: list[int] = []

    class FakeLibc:
        def mlockall(self, flags):
            calls.append(flags)
            return 0
    monkeypatch.setattr(memlock, "_libc", FakeLibc())
    return calls


def test_refused_lock_is_a_warning_and_leaves_new_mappings_unlocked(monkeypatch):
    calls = _record_mlockall(monkeypatch)
    monkeypatch.setattr(memlock, "_mlock_onfault", lambda addr, length: errno.EPERM)
    assert memlock.lock_touched() == [
        "mlock refused (Operation not permitted); page faults may stall ticks (raise LimitMEMLOCK / ulimit -l)"]
    assert calls == []        # no MCL_FUTURE: past the limit it would make every later mmap fail


def test_unreadable_pagemap_falls_back_to_locking_every_mapping(monkeypatch):
    calls = _record_mlockall(monkeypatch)

    def unreadable(gap=memlock.GAP_PAGES):
        raise PermissionError(errno.EACCES, "Permission denied", "/proc/self/pagemap")
    monkeypatch.setattr(memlock, "touched_ranges", unreadable)
    assert memlock.lock_touched() == [
        "/proc/self/pagemap unreadable (Permission denied): every mapping locked (VmLck counts them all)"]
    assert calls == [memlock.MCL_CURRENT | memlock.MCL_FUTURE | memlock.MCL_ONFAULT]

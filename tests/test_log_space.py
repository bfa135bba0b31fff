"""Free space: refused at start, watched while running; on a small file system the policy is applied,
no tick before it is lost and the log stays readable."""

import json
import sys
import textwrap

import numpy as np
import pytest

from stoftsmc_base.errors import InputError
from stoftsmc_daemon.log import CycleLogger, read_log
from tests.helpers.tmpfs import needs_tmpfs, run_on_tmpfs

# Runs inside a private mount namespace on a 2 MB tmpfs (unshare -rm: no root needed).
SCRIPT = textwrap.dedent('''
    import json, os, shutil, sys, time
    import numpy as np
    from stoftsmc_daemon.log import CycleLogger, read_log
    from stoftsmc_daemon.log.ring import STATUS_OK
    fs, out, policy = sys.argv[1], sys.argv[2], sys.argv[3]
    rng = np.random.default_rng(1)
    lg = CycleLogger(fs, {"case": "space"}, level="full", min_free_mb=0.8, on_full=policy, flush_s=0.01,
                     drop_when_full=False)
    lg.start()
    seen = after = None
    for k in range(20000):
        lg.record["tick"][0], lg.record["t"][0] = k, k * 1e-3
        lg.record["q"][0] = rng.normal(size=6)   # noise: ~700 B/tick on disk, fills 2 MB in ~2 s
        lg.commit()
        if k % 50 == 0:
            time.sleep(0.02)
        st = lg.health(time.monotonic_ns())
        if st != STATUS_OK and seen is None:
            seen = (k, st)
        if seen is not None and k - seen[0] >= 200:  # a 0.2 s controlled stop goes on committing
            after = k
            break
    files = lg.close()
    for f in files:
        shutil.copy(f, out)
    print(json.dumps({"seen": seen, "last_committed": after, "files": [os.path.basename(f) for f in files],
                      "free": os.statvfs(fs).f_bavail * os.statvfs(fs).f_frsize}))
''')




def _fill(tmp_path, policy):
    fs, out = tmp_path / "fs", tmp_path / "out"
    fs.mkdir()
    out.mkdir()
    (tmp_path / "s.py").write_text(SCRIPT)
    r = run_on_tmpfs(fs, "2m", f"exec {sys.executable} {tmp_path / 's.py'} {fs} {out} {policy}")
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout), out


@needs_tmpfs
@pytest.mark.parametrize("policy, status", [("stop", 1), ("drop", 2)])
def test_full_disk_applies_the_policy_and_the_log_stays_readable(tmp_path, policy, status):
    res, out = _fill(tmp_path, policy)
    assert res["seen"] is not None and res["seen"][1] == status, res
    assert res["free"] > 0.5e6  # the writer stopped before the reserve was used up: no write failed
    run = read_log(sorted(out.iterdir()))  # complete files: read_log refuses truncated ones
    ticks = run.cycles["tick"]
    assert ticks[0] == 0 and (np.diff(ticks) == 1).all()  # no tick lost before the policy applied
    full = [e for e in run.events if e["kind"] == "log_full"]
    assert len(full) == 1 and f"log.on_full={policy}" in full[0]["reason"]
    assert full[0]["tick"] <= res["seen"][0]
    if policy == "stop":  # the stop's ticks are logged too (the min_free_mb reserve holds them)
        assert ticks[-1] == res["last_committed"]
    else:  # drop: logging ended at the event; control went on
        assert full[0]["tick"] <= ticks[-1] < res["last_committed"]


def test_start_refused_when_the_folder_lacks_the_minimum(tmp_path):
    with pytest.raises(InputError, match=r"MB free, log.min_free_mb needs 1e\+12 MB"):
        CycleLogger(tmp_path, {}, min_free_mb=1e12).start()


# ENOSPC mid-chunk: one chunk of ticks is written, another process then fills the disk to leave the
# reserve plus 1 MB, and a burst of incompressible ticks makes the next chunk several MB: the free-space
# check before it passes (its estimate is 4 small chunks) and the chunk's write fails.
ENOSPC_SCRIPT = textwrap.dedent('''
    import json, os, shutil, sys, time
    import numpy as np
    from stoftsmc_daemon.log import CycleLogger
    from stoftsmc_daemon.log.ring import STATUS_OK
    fs, out, policy = sys.argv[1], sys.argv[2], sys.argv[3]
    rng = np.random.default_rng(1)
    lg = CycleLogger(fs, {"case": "enospc"}, level="full", min_free_mb=0.1, on_full=policy, flush_s=1.0,
                     drop_when_full=False)
    lg.start()
    rec = lg.record
    noisy = [n for n in rec.dtype.names if rec.dtype[n].base.kind == "f" and n != "t"]
    k, seen = 0, None

    def commit():
        global k
        rec["tick"][0], rec["t"][0] = k, k * 1e-3
        for n in noisy:                           # noise in every float field: incompressible
            rec[n][0] = rng.normal(size=rec[n][0].shape)
        lg.commit()
        k += 1

    for _ in range(100):
        commit()
    time.sleep(1.6)                               # the first chunk (ticks 0-99) is written
    st = os.statvfs(fs)
    with open(os.path.join(fs, "filler"), "wb") as f:
        f.write(b"x" * int(st.f_bavail * st.f_frsize - 1.1e6))
    burst = k
    t_end = time.monotonic() + 20
    while seen is None and time.monotonic() < t_end:
        commit()
        if k % 100 == 0:
            time.sleep(0.001)
            st_ = lg.health(time.monotonic_ns())
            if st_ != STATUS_OK:
                seen = (k, st_)
    for _ in range(50):
        commit()
    files = lg.close()
    for f in files:
        shutil.copy(f, out)
    print(json.dumps({"seen": seen, "burst": burst, "last_committed": k - 1,
                      "files": [os.path.basename(f) for f in files]}))
''')


@needs_tmpfs
@pytest.mark.parametrize("policy, status", [("stop", 1), ("drop", 2)])
def test_enospc_mid_chunk_ends_in_the_event_a_complete_file_and_the_policy(tmp_path, policy, status):
    fs, out = tmp_path / "fs", tmp_path / "out"
    fs.mkdir()
    out.mkdir()
    (tmp_path / "e.py").write_text(ENOSPC_SCRIPT)
    r = run_on_tmpfs(fs, "16m", f"exec {sys.executable} {tmp_path / 'e.py'} {fs} {out} {policy}")
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    res = json.loads(r.stdout)
    assert res["seen"] is not None and res["seen"][1] == status, res       # control told: stop / drop
    run = read_log(sorted(out.iterdir()))    # complete: read_log refuses a truncated file
    full = [e for e in run.events if e["kind"] == "log_full"]
    assert len(full) == 1, run.events
    why = full[0]["reason"]
    # the write failed (not the reserve check): the real ENOSPC path
    assert "a write failed (No space left on device)" in why and f"log.on_full={policy}" in why, why
    ticks = run.cycles["tick"]
    # every tick up to the file's last whole chunk, none after: the failed chunk's ticks are lost
    assert ticks[0] == 0 and (np.diff(ticks) == 1).all()
    # (every tick before the filler, in the first chunk; the burst's ticks from the failed chunk on are not)
    assert res["burst"] - 1 <= ticks[-1] < res["seen"][0], (int(ticks[-1]), res)

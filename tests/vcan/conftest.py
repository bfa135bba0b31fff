"""Real SocketCAN (vcan) test suite: fixtures, and the native/QEMU-guest runner.

Run from the repo root with ``pytest -m vcan`` (pyproject's addopts deselect
these tests otherwise).  Every test under ``tests/vcan/`` is marked ``vcan``
automatically; vcan tests must live here, because this file provides their
fixtures and the guest runner.

Fixtures for test authors
-------------------------
``vcan_channels`` (session) -> ``tuple[str, str]``
    The two CAN channels, ``("vcan0", "vcan1")`` unless
    ``STOFTSMC_VCAN_CHANNELS="a,b"`` says otherwise.  Before returning it
    checks that each interface exists, is a CAN device, is UP and accepts a
    bound CAN_RAW socket; otherwise the test FAILS (never skips) saying why.
    They are two separate buses: a frame sent on one never appears on the
    other.  Open buses with python-can, e.g.
    ``can.Bus(interface="socketcan", channel=vcan_channels[0])``.
``vcan_bus`` (function) -> ``open_bus(channel=None, **kwargs) -> can.BusABC``
    Opens a python-can ``socketcan`` bus (default: the first channel; kwargs
    go to ``can.Bus``) and shuts it down at teardown.  Every call is its own
    socket, so two buses on one channel see each other's frames like two
    nodes would; a bus does not receive its own frames unless
    ``receive_own_messages=True``.
``vcan_timeout`` (session) -> ``float``
    Seconds to wait for an expected frame: 2 natively, 30 in the QEMU guest,
    where Python runs 10-20x slower (``import can`` alone takes seconds).
    Use it for every wait; design guest tests around ticks of tens of ms or
    lockstep exchanges, never 1 ms timing.
``vcan_in_guest`` (session) -> ``bool``
    True when the tests run inside the QEMU guest.

How the suite runs (one line "vcan suite: ..." says which way)
--------------------------------------------------------------
``STOFTSMC_VCAN=auto`` (default)
    Native if the channels are up, or root can create them (``modprobe
    vcan``, ``ip link add dev vcan0 type vcan``, ``ip link set up vcan0``);
    else the QEMU guest.
``STOFTSMC_VCAN=native``  native only.
``STOFTSMC_VCAN=guest``   always the guest (to try the CI path on a laptop).

In guest mode the host session collects as usual, then boots one guest
(``scripts/vcan/run-in-guest.sh``) that runs pytest natively on exactly the
selected vcan tests.  The guest's output is streamed; its test reports are
then replayed into the host session, so the host's summary, exit status and
``--junitxml`` reflect the guest's results.  If neither way is possible, the
vcan tests FAIL with the reason.  Prepare a host for the guest once with
``bash scripts/vcan/setup-host.sh`` (as root).  The guest run is killed after
``STOFTSMC_VCAN_GUEST_TIMEOUT`` seconds (default: 600 plus 600 per test, a guard against a hung
guest: with one host core busy, boot, warm-up and collection took 380 s and the first two tests
371 s and 290 s with the kernels compiled on the host, 534 s and 259 s without).
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
REPO = HERE.parent.parent
RUNNER = REPO / "scripts" / "vcan" / "run-in-guest.sh"
IN_GUEST = os.environ.get("STOFTSMC_VCAN_IN_GUEST") == "1"
GUEST_BASE_S, GUEST_PER_TEST_S = 600.0, 600.0    # the guest run's default time limit (module docstring)
# First line run-in-guest.sh's guest script prints; marks the end of boot.
GUEST_READY = "stoftsmc-vcan: guest up:"
ARPHRD_CAN = 280  # /sys/class/net/*/type of CAN devices (linux/if_arp.h)
IFF_UP = 0x1

_MODE_KEY = pytest.StashKey["_Mode"]()


@dataclass
class _Mode:
    kind: str  # "native" | "guest" | "unavailable"
    detail: str  # shown after "vcan suite: "


# --------------------------------------------------------------------------
# Environment probing

def _channels() -> tuple[str, ...]:
    raw = os.environ.get("STOFTSMC_VCAN_CHANNELS", "vcan0,vcan1")
    return tuple(c.strip() for c in raw.split(",") if c.strip())


def _channel_problem(name: str) -> str | None:
    """Why ``name`` is not a usable CAN interface, or None if it is."""
    sysdir = Path("/sys/class/net") / name
    if not sysdir.exists():
        return f"{name}: no such network interface"
    try:
        if int((sysdir / "type").read_text()) != ARPHRD_CAN:
            return f"{name}: not a CAN interface"
        if not int((sysdir / "flags").read_text(), 16) & IFF_UP:
            return f"{name}: interface is down"
    except (OSError, ValueError) as exc:
        return f"{name}: cannot read {sysdir}: {exc}"
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no socket.AF_CAN"
    try:
        with socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW) as sock:
            sock.bind((name,))
    except OSError as exc:
        return f"{name}: cannot bind a CAN_RAW socket: {exc}"
    return None


def _problems(channels) -> list[str]:
    return [p for p in map(_channel_problem, channels) if p]


def _run(cmd: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, check=False)


def _try_native(channels) -> str | None:
    """Bring the channels up natively if possible; None on success, else why not."""
    problems = _problems(channels)
    if not problems:
        return None
    kernel = os.uname().release
    if os.geteuid() != 0:
        return f"{'; '.join(problems)}; not root, so cannot create them"
    ip = shutil.which("ip")
    if ip is None:
        return f"{'; '.join(problems)}; 'ip' not found (apt-get install iproute2)"
    modprobe = shutil.which("modprobe")
    if modprobe:
        # Failure shows up below as "cannot create"; the message is clearer there.
        _run([modprobe, "-q", "-a", "vcan", "can-raw"])
    for ch in channels:
        if not (Path("/sys/class/net") / ch).exists():
            res = _run([ip, "link", "add", "dev", ch, "type", "vcan"])
            if res.returncode:
                return f"kernel {kernel} cannot create {ch} ({res.stderr.strip() or 'ip link add failed'})"
        _run([ip, "link", "set", "up", ch])
    problems = _problems(channels)
    return "; ".join(problems) if problems else None


def _kernel_dir() -> Path:
    cache = os.environ.get("STOFTSMC_VCAN_CACHE") or REPO / ".cache" / "vcan-kernel"
    return Path(cache) / "current"


def _vng_bin_dir() -> Path | None:
    """The bin/ holding vng: the running venv's, else wherever PATH has it."""
    venv_bin = Path(sys.executable).parent
    if (venv_bin / "vng").exists():
        return venv_bin
    found = shutil.which("vng")
    return Path(found).parent if found else None


def _guest_problem() -> str | None:
    missing = []
    if not list((_kernel_dir() / "boot").glob("vmlinuz-*")):
        missing.append(f"no guest kernel cached in {_kernel_dir()}")
    for tool in ("qemu-system-x86_64", "busybox"):
        if not shutil.which(tool):
            missing.append(f"'{tool}' not installed")
    if _vng_bin_dir() is None:
        missing.append("virtme-ng ('vng') not installed in this venv (pip install -e '.[vm]')")
    if not missing:
        return None
    return ", ".join(missing) + "; fix: run as root `bash scripts/vcan/setup-host.sh`"


def _decide_mode() -> _Mode:
    channels = _channels()
    names = ", ".join(channels)
    wanted = os.environ.get("STOFTSMC_VCAN", "auto")
    if wanted not in ("auto", "native", "guest"):
        return _Mode("unavailable", f"UNAVAILABLE: STOFTSMC_VCAN={wanted!r}, expected auto, native or guest")
    if IN_GUEST:
        why = _try_native(channels)
        kver = os.environ.get("STOFTSMC_VCAN_GUEST_KERNEL", os.uname().release)
        if why:
            return _Mode("unavailable", f"UNAVAILABLE inside the QEMU guest: {why}")
        return _Mode("native", f"native {names} inside the QEMU guest (kernel {kver})")
    native_why = None
    if wanted in ("auto", "native"):
        native_why = _try_native(channels)
        if native_why is None:
            return _Mode("native", f"native {names} (kernel {os.uname().release})")
        if wanted == "native":
            return _Mode("unavailable", f"UNAVAILABLE (STOFTSMC_VCAN=native): {native_why}")
    guest_why = _guest_problem()
    if guest_why is None:
        return _Mode("guest", f"QEMU guest (virtme-ng, kernel {_kernel_dir().resolve().name})")
    why = f"no QEMU guest: {guest_why}"
    if native_why:
        why = f"no native vcan: {native_why}; {why}"
    return _Mode("unavailable", f"UNAVAILABLE: {why}")


# --------------------------------------------------------------------------
# Hooks

def _say(config, message: str) -> None:
    tr = config.pluginmanager.get_plugin("terminalreporter")
    if tr is None:
        print(message, flush=True)
    else:
        tr.ensure_newline()
        tr.write_line(message, bold=True)


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    # tryfirst: the mark must exist before `-m` deselection looks at it.
    for item in items:
        if HERE in Path(item.path).parents:
            item.add_marker(pytest.mark.vcan)


def pytest_configure(config):
    report_to = os.environ.get("STOFTSMC_VCAN_REPORT")
    if IN_GUEST and report_to:
        config.pluginmanager.register(_GuestReportWriter(config, report_to), "stoftsmc-vcan-report")


@pytest.hookimpl(tryfirst=True)
def pytest_runtestloop(session):
    config = session.config
    if config.option.collectonly or (
        session.testsfailed and not config.option.continue_on_collection_errors
    ):
        return None  # the default loop reports these
    vcan_items = [i for i in session.items if i.get_closest_marker("vcan")]
    if not vcan_items:
        return None
    mode = _decide_mode()
    config.stash[_MODE_KEY] = mode
    _say(config, f"vcan suite: {mode.detail}")
    if mode.kind == "native":
        return None  # ordinary in-process run

    host_items = [i for i in session.items if not i.get_closest_marker("vcan")]
    _run_on_host(session, host_items)
    if mode.kind == "unavailable":
        for item in vcan_items:
            _report_failure(item, f"vcan suite {mode.detail}")
        return True
    elsewhere = [i for i in vcan_items if HERE not in Path(i.path).parents]
    for item in elsewhere:
        _report_failure(item, f"vcan tests must live under {HERE.relative_to(REPO)}/ to run in the QEMU guest")
    _run_in_guest(session, [i for i in vcan_items if i not in elsewhere], mode)
    return True


def pytest_terminal_summary(terminalreporter, config):
    mode = config.stash.get(_MODE_KEY, None)
    if mode is not None:
        terminalreporter.write_line(f"vcan suite: {mode.detail}", bold=True)


def _run_on_host(session, items) -> None:
    """The default per-item loop, for non-vcan tests selected alongside."""
    for i, item in enumerate(items):
        nextitem = items[i + 1] if i + 1 < len(items) else None
        item.config.hook.pytest_runtest_protocol(item=item, nextitem=nextitem)
        _stop_if_asked(session)


def _stop_if_asked(session) -> None:
    if session.shouldfail:
        raise session.Failed(session.shouldfail)
    if session.shouldstop:
        raise session.Interrupted(session.shouldstop)


def _replay(item, reports) -> None:
    item.ihook.pytest_runtest_logstart(nodeid=item.nodeid, location=item.location)
    for rep in reports:
        item.ihook.pytest_runtest_logreport(report=rep)
    item.ihook.pytest_runtest_logfinish(nodeid=item.nodeid, location=item.location)


def _report_failure(item, message: str) -> None:
    """Fail ``item`` without running it (setup/call/teardown, as junitxml expects)."""
    now = time.time()
    keywords = {k: 1 for k in item.keywords}
    reports = [
        pytest.TestReport(item.nodeid, item.location, keywords, outcome, longrepr, when,
                          start=now, stop=now)
        for when, outcome, longrepr in (
            ("setup", "passed", None), ("call", "failed", message), ("teardown", "passed", None))
    ]
    _replay(item, reports)


# --------------------------------------------------------------------------
# Guest mode

class _GuestReportWriter:
    """In the guest: append every test report, serialized, to a --rwdir file."""

    def __init__(self, config, path: str):
        self._config = config
        self._file = open(path, "a", encoding="utf-8")

    def pytest_runtest_logreport(self, report):
        data = self._config.hook.pytest_report_to_serializable(config=self._config, report=report)
        self._file.write(json.dumps(data, default=str) + "\n")
        self._file.flush()  # the host reads it after the guest powers off

    def pytest_unconfigure(self, config):
        self._file.close()


def _guest_pytest_args(config) -> list[str]:
    """Options for the guest's pytest: the host's output options, none of its
    file outputs (the guest's filesystem is read-only)."""
    opt = config.option
    # Hypothesis' pytest plugin costs ~27 s of imports in the guest and vcan
    # tests need none of it (@given still works without the plugin).
    args = ["-p", "no:cacheprovider", "-p", "no:hypothesispytest", "-o", "addopts=",
            "-m", "vcan", f"--rootdir={config.rootpath}"]
    if config.inipath:
        args += ["-c", str(config.inipath)]
    if opt.verbose > 0:
        args.append("-" + "v" * opt.verbose)
    elif opt.verbose < 0:
        args.append("-" + "q" * -opt.verbose)
    args.append(f"--tb={opt.tbstyle}")
    args.append(f"--capture={opt.capture}")
    if opt.maxfail:
        args.append(f"--maxfail={opt.maxfail}")
    if opt.showlocals:
        args.append("-l")
    if opt.reportchars:
        args.append(f"-r{opt.reportchars}")
    tr = config.pluginmanager.get_plugin("terminalreporter")
    if tr is not None and tr.hasmarkup:
        args.append("--color=yes")
    return args


def _kill_group(proc: subprocess.Popen) -> None:
    """Stop the runner and its vng/QEMU children (their own process group)."""
    for sig, grace in ((signal.SIGTERM, 10), (signal.SIGKILL, 10)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(grace)
            return
        except subprocess.TimeoutExpired:
            continue


def _guest_runs_dir() -> Path:
    """A host folder the guest can write back into (--rwdir): never under /tmp, which the guest
    overlays privately — a checkout under /tmp (as CI may make) reports through /var/tmp instead."""
    if "STOFTSMC_VCAN_RUNS" in os.environ:
        return Path(os.environ["STOFTSMC_VCAN_RUNS"])
    repo_runs = REPO / ".cache" / "vcan-runs"
    if str(REPO) == "/tmp" or str(REPO).startswith("/tmp/"):
        return Path("/var/tmp/stoftsmc-vcan-runs")
    return repo_runs


def _run_in_guest(session, items, mode: _Mode) -> None:
    config = session.config
    runs = _guest_runs_dir()
    runs.mkdir(parents=True, exist_ok=True)
    outdir = Path(tempfile.mkdtemp(prefix="pytest.", dir=runs))
    report_file = outdir / "reports.jsonl"
    timeout = float(os.environ.get("STOFTSMC_VCAN_GUEST_TIMEOUT", GUEST_BASE_S + GUEST_PER_TEST_S * len(items)))

    env = dict(os.environ)
    env["PATH"] = f"{_vng_bin_dir()}{os.pathsep}{env.get('PATH', '')}"
    env["STOFTSMC_VCAN_REPORT"] = str(report_file)
    env.pop("PYTEST_ADDOPTS", None)  # may name host output files
    # The guest's kernels compiled here first, for the generic CPU the guest compiles for (seconds on
    # the host, minutes in the guest): tests/vcan/guest_kernels.py.
    env.setdefault("STOFTSMC_VCAN_WARM_UP", f"{shlex.quote(sys.executable)} -m tests.vcan.guest_kernels")
    # The repo is read-only in the guest; /tmp there is a writable overlay.
    env.setdefault("HYPOTHESIS_STORAGE_DIRECTORY", "/tmp/stoftsmc-vcan-hypothesis")
    tr = config.pluginmanager.get_plugin("terminalreporter")
    width = getattr(getattr(tr, "_tw", None), "fullwidth", None)
    if width:
        env["COLUMNS"] = str(width)  # guest output is a file: match the host's width
    # sys.executable by absolute path: the guest's python3 is the system one.
    cmd = ["bash", str(RUNNER), "--outdir", str(outdir), "--",
           sys.executable, "-m", "pytest", *_guest_pytest_args(config),
           *(item.nodeid for item in items)]

    def show(line: str) -> None:
        if tr is None:
            print(line, flush=True)
        else:
            tr.write_line(line)

    if tr is not None:
        tr.write_sep("-", f"booting QEMU guest for {len(items)} vcan tests (output follows)")
    start = time.monotonic()
    boot = None
    timed_out = threading.Event()
    proc = subprocess.Popen(cmd, cwd=config.rootpath, env=env, stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True)
    watchdog = threading.Timer(timeout, lambda: (timed_out.set(), _kill_group(proc)))
    watchdog.daemon = True
    watchdog.start()
    try:
        for raw in proc.stdout:
            line = raw.decode("utf-8", "replace").rstrip("\n")
            show(line)
            if boot is None and line.startswith(GUEST_READY):
                boot = time.monotonic() - start
                mode.detail += f", boot {boot:.0f} s"
                _say(config, f"vcan suite: {mode.detail}")
        status = proc.wait()
    except BaseException:  # Ctrl-C included: never leave a QEMU behind
        _kill_group(proc)
        raise
    finally:
        watchdog.cancel()
    mode.detail += f", guest run {time.monotonic() - start:.0f} s"
    if tr is not None:
        tr.write_sep("-", f"QEMU guest finished (runner exit status {status}); its results:")

    by_nodeid: dict[str, list] = {}
    if report_file.exists():
        for line in report_file.read_text(encoding="utf-8").splitlines():
            rep = config.hook.pytest_report_from_serializable(config=config, data=json.loads(line))
            by_nodeid.setdefault(rep.nodeid, []).append(rep)
    shutil.rmtree(outdir, ignore_errors=True)

    if timed_out.is_set():
        missing = f"the QEMU guest was killed after {timeout:.0f} s (STOFTSMC_VCAN_GUEST_TIMEOUT)"
    elif boot is None:
        missing = f"the QEMU guest did not boot (runner exit status {status}); see its output above"
    else:
        missing = f"no result from the QEMU guest (runner exit status {status}); see its output above"
    for item in items:
        reports = by_nodeid.get(item.nodeid)
        if reports:
            _replay(item, reports)
        else:
            _report_failure(item, missing)
        # -x/--maxfail: the guest stopped too; stop where it did.
        _stop_if_asked(session)


# --------------------------------------------------------------------------
# Fixtures (contract in the module docstring)

@pytest.fixture(scope="session")
def vcan_in_guest() -> bool:
    return IN_GUEST


@pytest.fixture(scope="session")
def vcan_timeout() -> float:
    return float(os.environ.get("STOFTSMC_VCAN_TIMEOUT", "30" if IN_GUEST else "2"))


@pytest.fixture(scope="session")
def vcan_channels() -> tuple[str, ...]:
    channels = _channels()
    if len(channels) < 2:
        pytest.fail(f"STOFTSMC_VCAN_CHANNELS must name two interfaces, got {channels!r}", pytrace=False)
    problems = _problems(channels)
    if problems:
        pytest.fail(
            "vcan channels not usable: " + "; ".join(problems)
            + " (run these tests with `pytest -m vcan`, which sets them up natively or in a QEMU guest)",
            pytrace=False,
        )
    return channels


@pytest.fixture
def vcan_bus(vcan_channels):
    import can  # here, not at module level: seconds of import in the guest

    buses = []

    def open_bus(channel: str | None = None, **kwargs) -> can.BusABC:
        bus = can.Bus(interface="socketcan", channel=channel or vcan_channels[0], **kwargs)
        buses.append(bus)
        return bus

    yield open_bus
    for bus in reversed(buses):
        bus.shutdown()

"""``stoftsmc install-systemd``: install the daemon's systemd unit, its config and the CAN links' networkd files.

Written under ``--prefix P`` (default ``/``):

- ``P/etc/systemd/system/stoftsmc.service``: the shipped unit (``systemd/stoftsmc.service``) with
  ``ExecStart`` = this interpreter's ``stoftsmc`` entry point, a ``BindsTo=``/``After=`` device
  dependency and a ``systemd-networkd-wait-online -i LINK:carrier`` for every SocketCAN link in
  ``bus.channels``, and ``ProtectHome=tmpfs`` + ``BindReadOnlyPaths=`` when the interpreter or the
  package lives under /home, /root or /run/user (``ProtectHome=yes`` would hide it from the service),
  ``BindReadOnlyPaths=`` when it lives under /tmp or /var/tmp (``PrivateTmp=yes`` would);
- ``P/etc/stoftsmc/config.yaml``: the config (copied; a config with ``base:`` is written resolved);
- ``P/etc/systemd/network/50-stoftsmc-LINK.network`` per link: bitrate, restart-ms and CAN FD
  data bitrate in networkd's ``[CAN]`` section; ``.link`` for the transmit queue length;
  ``.netdev`` creating the link for ``vcan*`` names (virtual CAN, testing without hardware).

- ``P/etc/systemd/system/stoftsmc.socket``: the command port by socket activation
  (``/run/stoftsmc/stoftsmc.sock``, mode 0660, group ``stoftsmc``; docs/command-port.md).

``--instance NAME`` (several arms on one PC) writes instead the template units
``stoftsmc@.service`` (config ``/etc/stoftsmc/%i.yaml``, logs ``/var/log/stoftsmc/%i``) and
``stoftsmc@.socket`` (``/run/stoftsmc/%i.sock``), the config as ``/etc/stoftsmc/NAME.yaml`` and this
arm's CAN links as a drop-in ``stoftsmc@NAME.service.d/50-links.conf``.

Nothing is enabled or started: the command prints the ``systemctl`` lines to do that.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from importlib import resources
from pathlib import Path

import yaml

from stoftsmc_base.errors import InputError

from ..config import load_config, load_config_data

UNIT = "stoftsmc.service"
SOCKET = "stoftsmc.socket"
TEMPLATE_UNIT, TEMPLATE_SOCKET = "stoftsmc@.service", "stoftsmc@.socket"
CONFIG_DEST = "/etc/stoftsmc/config.yaml"
WAIT_ONLINE = "/lib/systemd/systemd-networkd-wait-online"
# One tick's frames per link (SYNC + 2 per drive + event frames) with room to spare: a long queue
# only delays setpoints behind stale ones, a short one drops them under load.
TX_QUEUE_LEN = 128
RESTART_MS = 100          # bus-off recovery: the controller rejoins the bus after 100 ms
HOME_DIRS = ("/home", "/root", "/run/user")   # what ProtectHome= hides
TMP_DIRS = ("/tmp", "/var/tmp")               # what PrivateTmp= replaces with the unit's own


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.description = (
        "Install the daemon's systemd unit (ExecStart = this interpreter's stoftsmc), the config as "
        f"{CONFIG_DEST}, and one systemd-networkd .network file per SocketCAN link in bus.channels "
        "(bitrate, restart-ms, CAN FD data bitrate; vcan* links are created by a .netdev). "
        "Enables nothing; prints the systemctl commands.")
    p.add_argument("--prefix", default="/", metavar="P",
                   help="root to install under (default /; a temporary folder to inspect the files)")
    p.add_argument("--config", metavar="F", default=None,
                   help=f"YAML config to install as {CONFIG_DEST} (default: the one already at P{CONFIG_DEST})")
    p.add_argument("--no-networkd", action="store_true",
                   help="write no networkd files and do not wait for systemd-networkd (links set up another way)")
    p.add_argument("--dry-run", action="store_true", help="print the files instead of writing them")
    p.add_argument("--instance", metavar="NAME", default=None,
                   help="one arm of several: install the template units stoftsmc@.service and stoftsmc@.socket, "
                        "the config as /etc/stoftsmc/NAME.yaml (socket /run/stoftsmc/NAME.sock) and this arm's "
                        "links as a drop-in of stoftsmc@NAME.service")


def run(args: argparse.Namespace) -> int:
    prefix = Path(args.prefix)
    inst = args.instance
    if inst is not None and not re.fullmatch(r"[A-Za-z0-9_.-]{1,64}", inst):
        raise InputError(f"--instance {inst!r}: expected 1-64 letters, digits, '_', '.' or '-' (a systemd instance)")
    dest = CONFIG_DEST if inst is None else f"/etc/stoftsmc/{inst}.yaml"
    installed = prefix / dest.lstrip("/")
    source = Path(args.config) if args.config else installed
    if not source.is_file():
        raise InputError(f"--config: no config file {source} (name one with --config F)")
    cfg = load_config(source)
    links = [] if cfg.bus.interface != "socketcan" else [ch.channel for ch in cfg.bus.channels]
    files: dict[Path, str] = {}
    if not (installed.exists() and os.path.samefile(source, installed)):
        files[installed] = config_text(source)
    system = prefix / "etc/systemd/system"
    if inst is None:
        files[system / UNIT] = unit_text(
            template_text(), exec_start(), links, networkd=not args.no_networkd, home_paths=home_paths(),
            tmp_paths=home_paths(TMP_DIRS))
        files[system / SOCKET] = template_text(SOCKET)
    else:
        files[system / TEMPLATE_UNIT] = instance_unit_text(unit_text(
            template_text(), exec_start(), [], networkd=False, home_paths=home_paths(),
            tmp_paths=home_paths(TMP_DIRS)))
        files[system / TEMPLATE_SOCKET] = template_text(TEMPLATE_SOCKET)
        drop_in = links_drop_in(links, not args.no_networkd, inst)
        if drop_in:
            files[system / f"stoftsmc@{inst}.service.d" / "50-links.conf"] = drop_in
    if not args.no_networkd:
        for ch in cfg.bus.channels if links else ():
            for suffix, text in network_files(ch, source).items():
                files[prefix / "etc/systemd/network" / f"50-stoftsmc-{ch.channel}{suffix}"] = text
    for path, text in files.items():
        if args.dry_run:
            print(f"--- {path}\n{text}", end="" if text.endswith("\n") else "\n")
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
        print(f"wrote {path}")
    if not links:
        print(f"note: bus.interface is {cfg.bus.interface}, not socketcan: no CAN links to set up or wait for")
    if not args.dry_run and prefix.resolve() == Path("/"):
        units = f"{SOCKET} {UNIT}" if inst is None else f"stoftsmc@{inst}.socket stoftsmc@{inst}.service"
        services = ("systemd-networkd.service " if links and not args.no_networkd else "") + units
        print("next: groupadd --system stoftsmc (the command socket's group, once); udevadm control --reload; "
              f"systemctl daemon-reload; systemctl enable --now {services}")
    return 0


def template_text(name: str = UNIT) -> str:
    """A shipped unit: the checkout's systemd/ folder, else the installed package data."""
    beside = Path(__file__).resolve().parents[2] / "systemd" / name
    if beside.is_file():
        return beside.read_text(encoding="utf-8")
    return resources.files("stoftsmc_systemd").joinpath(name).read_text(encoding="utf-8")


def instance_unit_text(unit: str) -> str:
    """``stoftsmc@.service`` from the finished single-arm unit: config, logs and name per instance (%i).

    The unit's link blocks are empty here: each arm's links go into its own drop-in.
    """
    out = unit
    for old, new in (("--config /etc/stoftsmc/config.yaml", "--config /etc/stoftsmc/%i.yaml"),
                     ("--log-dir /var/log/stoftsmc", "--log-dir /var/log/stoftsmc/%i"),
                     ("LogsDirectory=stoftsmc\n", "LogsDirectory=stoftsmc/%i\n"),
                     ("Description=stoftsmc STO-FTSMC drive controller (CiA 402 over CAN)",
                      "Description=stoftsmc STO-FTSMC drive controller (CiA 402 over CAN), arm %i")):
        if old not in out:
            raise RuntimeError(f"systemd/{UNIT}: no {old.strip()!r} to make the template unit from")
        out = out.replace(old, new)
    head = ("# stoftsmc@NAME: one arm of several on this PC, config /etc/stoftsmc/NAME.yaml, command socket\n"
            "# /run/stoftsmc/NAME.sock (stoftsmc@.socket), CAN links in stoftsmc@NAME.service.d/50-links.conf.\n"
            "# Written by `stoftsmc install-systemd --instance NAME` from stoftsmc.service:\n")
    return head + out


def links_drop_in(links: list[str], networkd: bool, inst: str) -> str:
    """One arm's device dependencies and networkd wait, as a drop-in of ``stoftsmc@NAME.service``."""
    if not links:
        return ""
    unit, wait = _link_lines(links, networkd)
    text = (f"# stoftsmc@{inst}: the CAN links of /etc/stoftsmc/{inst}.yaml, written by stoftsmc install-systemd\n"
            "[Unit]\n" + "".join(x + "\n" for x in unit))
    if wait:
        text += "\n[Service]\n" + "".join(x + "\n" for x in wait)
    return text


def _link_lines(links: list[str], networkd: bool) -> tuple[list[str], list[str]]:
    devices = " ".join(f"sys-subsystem-net-devices-{link}.device" for link in links)
    unit_lines = []
    if links:
        unit_lines = ["# The daemon stops (controlled) if a CAN adapter disappears, and starts only once each link exists.",
                      f"BindsTo={devices}", f"After={devices}"]
    if links and networkd:
        unit_lines.append("After=systemd-networkd.service")
    wait_lines = []
    if links and networkd:
        wait_lines = ["# systemd-networkd has set the bitrate and brought every link up (carrier) before the daemon opens it.",
                      f"ExecStartPre={WAIT_ONLINE} --timeout=60 " + " ".join(f"-i {link}:carrier" for link in links)]
    return unit_lines, wait_lines


def exec_start() -> str:
    """This interpreter's ``stoftsmc`` (the venv's entry point), else ``python -m`` the CLI."""
    script = Path(sys.executable).parent / "stoftsmc"
    if script.is_file() and os.access(script, os.X_OK):
        return str(script)
    return f"{sys.executable} -m stoftsmc_daemon.cli"


def home_paths(dirs: tuple[str, ...] = HOME_DIRS) -> list[str]:
    """Folders under ``dirs`` (default: the home directories) the service must read: the venv, the
    interpreter, the sources."""
    import stoftsmc_daemon
    import stoftsmc_drivers

    candidates = {Path(sys.prefix), Path(sys.base_prefix), Path(os.path.realpath(sys.executable)).parent,
                  Path(stoftsmc_daemon.__file__).resolve().parents[1],
                  Path(stoftsmc_drivers.__file__).resolve().parents[1]}
    inside = sorted(str(p) for p in candidates
                    if any(str(p) == h or str(p).startswith(h + "/") for h in dirs))
    # Keep the outermost: a bind of /root/x already holds /root/x/y.
    return [p for p in inside if not any(p != q and p.startswith(q + "/") for q in inside)]


def _replace_block(text: str, name: str, lines: list[str]) -> str:
    start, end = f"# >>> install-systemd: {name}\n", f"# <<< install-systemd: {name}\n"
    i, j = text.index(start), text.index(end)
    return text[:i + len(start)] + "".join(line + "\n" for line in lines) + text[j:]


def unit_text(template: str, exe: str, links: list[str], *, networkd: bool, home_paths: list[str],
              tmp_paths: list[str] | None = None) -> str:
    """The unit for these links and this interpreter (template lines between the markers replaced)."""
    unit_lines, wait_lines = _link_lines(links, networkd)
    home = ["ProtectHome=yes"]
    if home_paths:
        home = ["# The interpreter or the package lives in a home folder: hide the rest of it.",
                "ProtectHome=tmpfs", "BindReadOnlyPaths=" + " ".join(home_paths)]
    if tmp_paths:
        # systemd mounts the unit's own /tmp first, then binds these paths into it
        home += ["# The interpreter or the package lives under a temporary folder, which PrivateTmp= replaces.",
                 "BindReadOnlyPaths=" + " ".join(tmp_paths)]
    text = _replace_block(template, "links", unit_lines)
    text = _replace_block(text, "wait", wait_lines)
    text = _replace_block(text, "home", home)
    out = []
    for line in text.splitlines(keepends=True):
        # Both the live ExecStart and the commented example name the entry point.
        out.append(line.replace("/usr/local/bin/stoftsmc ", exe + " ", 1)
                   if line.lstrip("# ").startswith("ExecStart=") else line)
    return "".join(out)


def config_text(source: Path) -> str:
    raw = source.read_text(encoding="utf-8")
    data = yaml.safe_load(raw)
    if not (isinstance(data, dict) and "base" in data):
        return raw
    # base: names a file relative to the source; the installed copy must stand alone.
    return (f"# {source.resolve()} with its base: resolved, written by stoftsmc install-systemd\n"
            + yaml.safe_dump(load_config_data(source), sort_keys=False))


def network_files(ch, source: Path) -> dict[str, str]:
    """networkd files for one channel: ``.network`` (+ ``.link``, or ``.netdev`` for vcan)."""
    head = f"# bus.channels.{ch.name} of {source.resolve()}, written by stoftsmc install-systemd\n"
    link = ch.channel
    if link.startswith("vcan"):
        # Virtual CAN has no bit timing: networkd creates it and brings it up.
        return {
            ".netdev": f"{head}[NetDev]\nName={link}\nKind=vcan\n",
            ".network": f"{head}[Match]\nName={link}\n\n[Link]\nRequiredForOnline=carrier\n",
        }
    can = [f"BitRate={ch.bitrate}", f"RestartSec={RESTART_MS}ms"]
    if ch.fd:
        can += ["FDMode=yes", f"DataBitRate={ch.data_bitrate}"]
    return {
        # A CAN link has no address: "carrier" (up, bus joined) is as online as it gets.
        ".network": (f"{head}[Match]\nName={link}\n\n[Link]\nRequiredForOnline=carrier\n\n[CAN]\n"
                     + "".join(c + "\n" for c in can)),
        ".link": (f"{head}[Match]\nOriginalName={link}\n\n[Link]\n"
                  f"TransmitQueueLength={TX_QUEUE_LEN}\n"),
    }

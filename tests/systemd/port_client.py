"""Guest side of the systemd test: JSON-RPC requests to command ports, the replies kept verbatim.

Usage: python port_client.py OUT REQUESTS. REQUESTS is a JSON list of [socket, method] or
[socket, method, params]. One connection per socket, opened first (a connection to a
socket-activated port starts its service); every request is sent before any reply is read, so
several daemons answer at once. OUT gets one JSON line per request, in order:
``{"socket", "method", "uid", "reply"}`` with the decoded reply, or ``"failed"`` (why no reply
came). Standard library only: it runs as any user.
"""

import json
import os
import socket
import sys
import time

TIMEOUT_S = 900.0      # a socket-activated daemon first starts up (slow under TCG) and then answers


def main(out_path: str, spec: str) -> int:
    requests = json.loads(spec)
    conns: dict[str, socket.socket] = {}
    failed: dict[str, str] = {}
    for path, *_ in requests:
        if path in conns or path in failed:
            continue
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.settimeout(TIMEOUT_S)
        try:
            s.connect(path)
            conns[path] = s
        except OSError as exc:
            failed[path] = f"connect: {exc}"
    for i, (path, method, *params) in enumerate(requests):
        if path in conns:
            line = {"jsonrpc": "2.0", "id": i, "method": method, "params": params[0] if params else {}}
            conns[path].sendall(json.dumps(line).encode() + b"\n")
    bufs = {path: b"" for path in conns}
    replies: dict[int, dict] = {}
    end = time.monotonic() + TIMEOUT_S
    for i, (path, _method, *_) in enumerate(requests):
        while path in conns and i not in replies and path not in failed:
            if b"\n" in bufs[path]:
                line, bufs[path] = bufs[path].split(b"\n", 1)
                msg = json.loads(line)
                if "id" in msg:
                    replies[msg["id"]] = msg
                continue
            try:
                conns[path].settimeout(max(0.1, end - time.monotonic()))
                data = conns[path].recv(1 << 16)
            except OSError as exc:
                failed[path] = f"recv: {exc}"
                break
            if not data:
                failed[path] = "the daemon closed the connection"
                break
            bufs[path] += data
    with open(out_path, "w") as out:
        for i, (path, method, *_) in enumerate(requests):
            row = {"socket": path, "method": method, "uid": os.getuid()}
            row.update({"reply": replies[i]} if i in replies else {"failed": failed.get(path, "no reply")})
            out.write(json.dumps(row) + "\n")
    for s in conns.values():
        s.close()
    return 0 if len(replies) == len(requests) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2]))

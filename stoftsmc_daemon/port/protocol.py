"""The command port's wire format: newline-delimited JSON-RPC 2.0, one object per line (UTF-8).

Requests carry ``jsonrpc: "2.0"``, ``id`` (a string or integer), ``method`` and ``params`` (an
object, may be omitted when empty); replies carry ``result`` or ``error {code, message}``;
server pushes are notifications (no ``id``). Batches are not supported (-32600).
Codes (docs/command-port.md): the JSON-RPC ones, and the application's in -32000..-32099.
"""

from __future__ import annotations

import json
import math

PROTOCOL_VERSION = 1
MAX_LINE = 64 * 1024          # bytes per line, newline included; a longer line closes the connection

PARSE_ERROR = -32700
INVALID_REQUEST = -32600
METHOD_NOT_FOUND = -32601
INVALID_PARAMS = -32602
INTERNAL_ERROR = -32603
REFUSED_IN_STATE = -32000     # not in this state (motion in FAULT or while stopping, set_gains while moving...)
OUTSIDE_LIMITS = -32001       # a target, a limit or a planned motion outside the joint or configured limits
NOT_PERMITTED = -32002        # the caller is not an operator
BUSY = -32003                 # another client holds the motion lease
TIMEOUT = -32004              # wait: the motion did not finish in time
OVERLOADED = -32005           # too many requests (stream setpoints faster than the port takes them)

CODES = {PARSE_ERROR: "parse error", INVALID_REQUEST: "invalid request", METHOD_NOT_FOUND: "method not found",
         INVALID_PARAMS: "invalid params", INTERNAL_ERROR: "internal error", REFUSED_IN_STATE: "refused in this state",
         OUTSIDE_LIMITS: "outside limits", NOT_PERMITTED: "not permitted", BUSY: "busy", TIMEOUT: "timeout",
         OVERLOADED: "overloaded"}


class PortError(Exception):
    """A request that gets an error reply: ``code`` (above) and a one-line ``message``."""

    def __init__(self, code: int, message: str):
        super().__init__(message)
        self.code, self.message = code, message


def _no_constant(name: str):
    raise ValueError(f"{name} is not a JSON number")


def parse_request(line: bytes) -> tuple[object, str, dict]:
    """(id, method, params) of one request line; PortError otherwise. id is None for a notification."""
    try:
        msg = json.loads(line, parse_constant=_no_constant)
    except (ValueError, RecursionError) as exc:
        raise PortError(PARSE_ERROR, f"not JSON: {str(exc).splitlines()[0][:200]}") from None
    if not isinstance(msg, dict):
        raise PortError(INVALID_REQUEST, f"expected a JSON object, got {type(msg).__name__}")
    rid = msg.get("id")
    if rid is not None and (isinstance(rid, bool) or not isinstance(rid, (str, int))):
        raise PortError(INVALID_REQUEST, f"id: expected a string or an integer, got {type(rid).__name__}")
    if msg.get("jsonrpc") != "2.0":
        raise PortError(INVALID_REQUEST, 'jsonrpc: expected "2.0"')
    method = msg.get("method")
    if not isinstance(method, str) or not method:
        raise PortError(INVALID_REQUEST, "method: expected a non-empty string")
    params = msg.get("params", {})
    if params is None:
        params = {}
    if not isinstance(params, dict):
        raise PortError(INVALID_PARAMS, f"params: expected an object, got {type(params).__name__}")
    return rid, method, params


def request_id(line: bytes) -> object:
    """The id of a request that failed validation, when it can be read (else None)."""
    try:
        msg = json.loads(line)
    except (ValueError, RecursionError):
        return None
    rid = msg.get("id") if isinstance(msg, dict) else None
    return rid if isinstance(rid, (str, int)) and not isinstance(rid, bool) else None


def _clean(x):
    """JSON cannot hold NaN/inf: they go out as null."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return x


def encode(obj: dict) -> bytes:
    # the walk that nulls NaN/inf costs as much as the encoding (8 of 15 us for a state reply): only
    # when the plain encoding refuses a non-finite float
    try:
        text = json.dumps(obj, separators=(",", ":"), allow_nan=False)
    except ValueError:
        text = json.dumps(_clean(obj), separators=(",", ":"), allow_nan=False)
    return text.encode() + b"\n"


def reply(rid, result) -> bytes:
    return encode({"jsonrpc": "2.0", "id": rid, "result": result})


def error(rid, code: int, message: str) -> bytes:
    return encode({"jsonrpc": "2.0", "id": rid, "error": {"code": code, "message": message}})


def notification(method: str, params: dict) -> bytes:
    return encode({"jsonrpc": "2.0", "method": method, "params": params})


def request(rid, method: str, params: dict | None = None) -> bytes:
    return encode({"jsonrpc": "2.0", "id": rid, "method": method, "params": params or {}})


# ------------------------------------------------------------------ params checks


def number(params: dict, key: str, *, lo: float | None = None, hi: float | None = None,
           default: float | None = None) -> float:
    x = params.get(key, default)
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise PortError(INVALID_PARAMS, f"{key}: expected a finite number, got {x!r}"[:300])
    if (lo is not None and x < lo) or (hi is not None and x > hi):
        raise PortError(INVALID_PARAMS, f"{key}: expected a number in [{lo}, {hi}], got {x!r}")
    return float(x)


def string(params: dict, key: str) -> str:
    x = params.get(key)
    if not isinstance(x, str) or not x:
        raise PortError(INVALID_PARAMS, f"{key}: expected a non-empty string, got {x!r}"[:300])
    return x


def only(params: dict, allowed: tuple[str, ...], method: str) -> None:
    extra = sorted(set(params) - set(allowed))
    if extra:
        raise PortError(INVALID_PARAMS, f"{method}: unknown parameter {extra[0]!r} (expected "
                        f"{', '.join(allowed) or 'none'})")

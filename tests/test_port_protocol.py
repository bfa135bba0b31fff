"""The command port's request parsing: every malformed line is one PortError with the JSON-RPC code."""

from __future__ import annotations

import pytest

from stoftsmc_daemon.port.planner import finite_vector
from stoftsmc_daemon.port.protocol import (
    INVALID_PARAMS,
    INVALID_REQUEST,
    PARSE_ERROR,
    PortError,
    error,
    parse_request,
    reply,
    request_id,
)


@pytest.mark.parametrize("line, code, text", [
    (b"{", PARSE_ERROR, "not JSON"),
    (b"\xff\xfe{}", PARSE_ERROR, "not JSON"),
    (b'{"jsonrpc":"2.0","id":1,"method":"state","params":{"x":NaN}}', PARSE_ERROR, "NaN is not a JSON number"),
    (b"[" * 50000 + b"]" * 50000, PARSE_ERROR, "not JSON"),
    (b"42", INVALID_REQUEST, "expected a JSON object, got int"),
    (b'{"jsonrpc":"2.0","id":[1],"method":"state"}', INVALID_REQUEST, "id: expected a string or an integer"),
    (b'{"jsonrpc":"2.0","id":true,"method":"state"}', INVALID_REQUEST, "id: expected a string or an integer"),
    (b'{"id":1,"method":"state"}', INVALID_REQUEST, 'jsonrpc: expected "2.0"'),
    (b'{"jsonrpc":"2.0","id":1,"method":""}', INVALID_REQUEST, "method: expected a non-empty string"),
    (b'{"jsonrpc":"2.0","id":1,"method":"state","params":[1]}', INVALID_PARAMS, "params: expected an object"),
])
def test_malformed_lines(line, code, text):
    with pytest.raises(PortError) as err:
        parse_request(line)
    assert err.value.code == code and text in err.value.message
    assert "\n" not in err.value.message and len(err.value.message) < 400


def test_a_good_request_and_the_id_of_a_bad_one():
    assert parse_request(b'{"jsonrpc":"2.0","id":"a","method":"hold"}') == ("a", "hold", {})
    assert request_id(b'{"jsonrpc":"1.0","id":7,"method":"hold"}') == 7
    assert request_id(b"{") is None


@pytest.mark.parametrize("value, text", [
    ([1e400, 0, 0, 0, 0, 0], "q[0]: expected a finite number, got inf"),   # overflows to inf in the parser
    ([0, 0, 0, 0, 0], "q: expected a list of 6 numbers, got 5 items"),
    ("home", "q: expected a list of 6 numbers, got str"),
    ([0, 0, 0, 0, 0, None], "q[5]: expected a finite number, got None"),
    ([0, 0, 0, 0, False, 0], "q[4]: expected a finite number, got False"),
])
def test_vectors(value, text):
    with pytest.raises(PortError) as err:
        finite_vector(value, 6, "q")
    assert err.value.code == INVALID_PARAMS and err.value.message == text


def test_replies_are_one_line_of_json_without_nan():
    assert reply(1, {"x": float("nan")}) == b'{"jsonrpc":"2.0","id":1,"result":{"x":null}}\n'
    assert error(None, -32700, "bad") == b'{"jsonrpc":"2.0","id":null,"error":{"code":-32700,"message":"bad"}}\n'

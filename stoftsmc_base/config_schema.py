"""Building blocks for config schemas (pydantic v2), shared by every module that owns a section.

Each part of the product declares its own section next to its code, as a
:class:`Section` subclass whose fields use the types below; the loader
(:mod:`stoftsmc_daemon.config`) assembles them and turns every validation error
of a file into one line ``key.path: expected ..., got ...`` (see
:func:`error_lines`). Unknown keys are errors: a typo must not silently fall
back to a default on a machine that moves a real arm.

Units are SI throughout (rad, rad/s, N·m, A, s) unless a key's name says
otherwise (``_ms``, ``_mb``).
"""

from __future__ import annotations

import math
import re
from typing import Annotated, Any, Literal, get_args, get_origin

import numpy as np
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    PlainSerializer,
    StringConstraints,
    ValidationError,
    WithJsonSchema,
)
from pydantic_core import InitErrorDetails, PydanticCustomError

N_JOINTS = 6


class Section(BaseModel):
    """A config section: unknown keys refused, immutable once read, numpy arrays allowed."""

    model_config = ConfigDict(extra="forbid", frozen=True, arbitrary_types_allowed=True,
                              validate_default=True, populate_by_name=True)


def fail(message: str, **ctx: Any) -> PydanticCustomError:
    """An error for :func:`error_lines`; ``key=`` names a key below the one being validated
    (``key="end"``, ``key="[2].node_id"``), ``index=`` a joint of a vector."""
    return PydanticCustomError("stoftsmc", message, ctx or None)


_fail = fail


class Problems:
    """Several cross-key problems of one section, raised together from a model validator::

        problems = Problems()
        problems.add("drives[2].node_id", "node 2 used twice on can0")
        problems.raise_if_any()     # every one becomes its own error line, under this section's path
    """

    def __init__(self) -> None:
        self.items: list[InitErrorDetails] = []

    def add(self, key: str, message: str) -> None:
        loc = tuple(int(p) if p.isdigit() else p for p in re.findall(r"[^.\[\]]+", key))
        self.items.append(InitErrorDetails(type=PydanticCustomError("stoftsmc", message), loc=loc, input=None))

    def raise_if_any(self) -> None:
        if self.items:
            raise ValidationError.from_exception_data("config", self.items)


def Choice(*options: str) -> Any:
    """One of ``options`` (a YAML string); the message lists them all."""
    return Literal[options]  # type: ignore[valid-type]


NonEmptyStr = Annotated[str, StringConstraints(min_length=1, strict=True)]


def _bound_text(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool, value: float) -> str | None:
    if lo is not None and (value < lo or (lo_open and value == lo)):
        return f"expected {'>' if lo_open else '>='} {lo:g}, got {value!r}"
    if hi is not None and (value > hi or (hi_open and value == hi)):
        return f"expected {'<' if hi_open else '<='} {hi:g}, got {value!r}"
    return None


def to_number(value: Any, *, integer: bool = False) -> float | int:
    """A finite number from YAML; PyYAML (YAML 1.1) reads ``4.4e4`` (no exponent sign) as a string."""
    if isinstance(value, str):
        try:
            value = float(value)
        except ValueError:
            raise _fail("expected a number, got {got}", got=repr(value)) from None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _fail("expected a number, got {got}", got=repr(value))
    if not math.isfinite(value):
        raise _fail("expected a finite number, got {got}", got=repr(value))
    if integer:
        if not float(value).is_integer():
            raise _fail("expected an integer, got {got}", got=repr(value))
        return int(value)
    return float(value)


def Number(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
           hi_open: bool = False, integer: bool = False) -> Any:
    """A float (or int) field type with optional bounds, e.g. ``h: Number(0, 0.1, lo_open=True)``."""

    def check(value: Any) -> float | int:
        x = to_number(value, integer=integer)
        bad = _bound_text(lo, hi, lo_open, hi_open, x)
        if bad:
            raise _fail(bad)
        return x

    schema: dict[str, Any] = {"type": "integer" if integer else "number"}
    if lo is not None:
        schema["exclusiveMinimum" if lo_open else "minimum"] = lo
    if hi is not None:
        schema["exclusiveMaximum" if hi_open else "maximum"] = hi
    return Annotated[int if integer else float, BeforeValidator(check), WithJsonSchema(schema)]


def read_vector(value: Any, *, n: int = N_JOINTS, lo: float | None = None, hi: float | None = None,
                lo_open: bool = False, hi_open: bool = False) -> np.ndarray:
    """A scalar (broadcast to every joint: a diagonal gain) or ``n`` numbers -> read-only float64 array."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (int, float, str)) and not isinstance(value, bool):
        value = [value] * n
    if not isinstance(value, (list, tuple)):
        raise _fail("expected a number or a list of {n} numbers, got {got}", n=n, got=repr(value))
    if len(value) != n:
        raise _fail("expected {n} numbers (one per joint), got {got}", n=n, got=len(value))
    out = np.empty(n, dtype=np.float64)
    for i, x in enumerate(value):
        try:
            out[i] = to_number(x)
        except PydanticCustomError as exc:
            raise _fail("[{index}] " + exc.message(), index=i) from None
        bad = _bound_text(lo, hi, lo_open, hi_open, float(out[i]))
        if bad:
            raise _fail("[{index}] " + bad, index=i)
    out.flags.writeable = False
    return out


def Vector(lo: float | None = None, hi: float | None = None, *, n: int = N_JOINTS,
           lo_open: bool = False, hi_open: bool = False) -> Any:
    """A per-joint (or ``n``-element) vector field type; a scalar is broadcast."""
    item: dict[str, Any] = {"type": "number"}
    if lo is not None:
        item["exclusiveMinimum" if lo_open else "minimum"] = lo
    if hi is not None:
        item["exclusiveMaximum" if hi_open else "maximum"] = hi
    schema = {"anyOf": [item, {"type": "array", "items": item, "minItems": n, "maxItems": n}]}
    return Annotated[
        np.ndarray,
        BeforeValidator(lambda v: read_vector(v, n=n, lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open)),
        PlainSerializer(lambda a: a.tolist(), return_type=list),
        WithJsonSchema(schema),
    ]


def _path(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out


def _inner_models(ann: Any) -> tuple[list[type[BaseModel]], bool]:
    """The models inside a field type, and whether a mapping key comes before them in a location."""
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return [ann], False
    origin, args = get_origin(ann), get_args(ann)
    if origin is Annotated:
        return _inner_models(args[0])
    if origin is dict and len(args) == 2:
        return _inner_models(args[1])[0], True
    found: list[type[BaseModel]] = []
    for a in args:
        found += [m for m in _inner_models(a)[0] if m not in found]
    return found, False


def _allowed_keys(model: type[BaseModel] | None, loc: tuple[Any, ...]) -> list[str] | None:
    """The keys the section at ``loc`` (pydantic's, tags included) accepts, for an 'unknown key' message."""
    models, skip = ([model] if model else []), False
    for part in loc:
        if isinstance(part, str) and part.startswith(TAG_PREFIX):   # pick the variant of a tagged union
            tag = part[len(TAG_PREFIX):]
            models = [m for m in models if tag in get_args(m.model_fields.get("kind").annotation or ())
                      ] if all("kind" in m.model_fields for m in models) else []
            continue
        if isinstance(part, str) and part.startswith("function-"):   # a validator step, not a key
            continue
        if skip or isinstance(part, int):                            # a mapping's key or a list index
            skip = False
            continue
        if len(models) != 1:
            return None
        field = next((f for name, f in models[0].model_fields.items() if part in (name, f.alias)), None)
        if field is None:
            return None
        models, skip = _inner_models(field.annotation)
    if len(models) != 1:
        return None
    return sorted(f.alias or name for name, f in models[0].model_fields.items())


TAG_PREFIX = "kind="   # Tag() names of a kind-discriminated union (see stoftsmc_daemon/reference/kinds.py)

_TEMPLATES = {
    "missing": "required key is missing",
    "greater_than": "expected > {gt}, got {input!r}",
    "greater_than_equal": "expected >= {ge}, got {input!r}",
    "less_than": "expected < {lt}, got {input!r}",
    "less_than_equal": "expected <= {le}, got {input!r}",
    "bool_type": "expected true or false, got {input!r}",
    "bool_parsing": "expected true or false, got {input!r}",
    "string_type": "expected a string, got {input!r}",
    "string_too_short": "expected a non-empty string, got {input!r}",
    "int_type": "expected an integer, got {input!r}",
    "int_from_float": "expected an integer, got {input!r}",
    "int_parsing": "expected an integer, got {input!r}",
    "float_type": "expected a number, got {input!r}",
    "float_parsing": "expected a number, got {input!r}",
    "list_type": "expected a list, got {type}",
    "tuple_type": "expected a list, got {type}",
}


def error_lines(exc: ValidationError, model: type[BaseModel] | None = None) -> list[str]:
    """One ``key.path: what was expected, got what`` line per error of ``exc``, in document order."""
    lines = []
    for err in exc.errors(include_url=False):
        # drop pydantic's validator and union-tag steps ("function-after[...]", "kind=sinusoid")
        loc = tuple(p for p in err["loc"] if not (isinstance(p, str) and (p.startswith("function-")
                                                                             or p.startswith(TAG_PREFIX)
                                                                             or p.endswith("()"))))
        kind, ctx, value = err["type"], err.get("ctx") or {}, err.get("input")
        path = _path(loc)
        if kind == "stoftsmc" and "index" in ctx:
            msg = err["msg"]
            idx = f"[{ctx['index']}] "
            path, msg = path + msg[: len(idx) - 1], msg[len(idx):]
        elif kind == "stoftsmc" and "key" in ctx:
            key = str(ctx["key"])
            path = (path + key if key.startswith("[") else f"{path}.{key}" if path else key)
            msg = err["msg"]
        elif kind == "union_tag_invalid":
            path = f"{path}.{TAG_PREFIX[:-1]}"   # the key that picks the variant
            tags = ", ".join(t.strip(" '").removeprefix(TAG_PREFIX) for t in str(ctx.get("expected_tags", "")).split(","))
            msg = f"expected one of {tags}, got {str(ctx.get('tag', '')).removeprefix(TAG_PREFIX)!r}"
        elif kind == "union_tag_not_found":
            if isinstance(value, dict):
                path, msg = f"{path}.{TAG_PREFIX[:-1]}", "required key is missing"
            else:
                msg = f"expected a mapping, got {type(value).__name__}"
        elif kind in ("model_type", "dict_type", "model_attributes_type"):
            msg = f"expected a mapping, got {type(value).__name__}"
        elif kind == "extra_forbidden":
            allowed = _allowed_keys(model, tuple(err["loc"])[:-1])
            msg = "unknown key" + (f" (allowed here: {', '.join(allowed)})" if allowed else "")
        elif kind in ("literal_error", "enum"):
            expected = str(ctx.get("expected", "")).replace("'", "").replace(" or ", ", ")
            msg = f"expected one of {expected}, got {value!r}"
        elif kind in _TEMPLATES:
            msg = _TEMPLATES[kind].format(input=value, type=type(value).__name__, **ctx)
        else:
            msg = err["msg"].removeprefix("Value error, ").removeprefix("Assertion failed, ")
        lines.append(f"{path or '<top>'}: {msg}")
    return lines

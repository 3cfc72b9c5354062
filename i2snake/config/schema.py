"""Typed, validated configuration: YAML mappings → frozen dataclasses.

A configuration class is a frozen dataclass whose fields carry a type annotation and, where a
number has a physical meaning, a :func:`param` with its unit and its allowed range.  The loader
rejects unknown keys, wrong types, out-of-range numbers and failed cross-field checks, each with
a one-line :class:`~i2snake.errors.ConfigError` naming the file, the dotted key and what was
expected.  Nothing starts half-configured.

Supported field types: ``float``, ``int``, ``bool``, ``str``, ``Literal[...]``, fixed and
variable tuples (``tuple[float, float]``, ``tuple[float, ...]``), ``list[X]``, ``dict[str, X]``,
``X | None`` and nested configuration dataclasses.

Cross-field checks: a dataclass may define ``_problems(self) -> list[tuple[str, str]]``
returning ``(key, expected)`` pairs; the first one becomes the error.

Built from Python rather than a file, a class whose ``__post_init__`` calls
:func:`check_bounds` refuses what its file would be refused for just the same (an
:class:`~i2snake.errors.InvalidInput` naming the class and the field): an out-of-range number,
a choice it does not have, a wrong type, a failed cross-field check.  The control algorithms'
parameters do, since a negative damping or period integrates away silently.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re
import types
import typing
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin

import numpy as np
import yaml

from i2snake.errors import ConfigError, InvalidInput

T = TypeVar("T")


def param(
    default: Any = dataclasses.MISSING,
    *,
    unit: str = "",
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    doc: str = "",
    default_factory: Any = dataclasses.MISSING,
) -> Any:
    """A dataclass field with a unit, a range and a description.

    Args:
        default: Default value (SI units).
        unit: Unit of the value, e.g. ``"m"`` or ``"rad"``; shown in errors.
        gt, ge, lt, le: Bounds (strict and inclusive) that every number in the value obeys.
        doc: One-line description.
        default_factory: As in :func:`dataclasses.field`.
    """
    meta = {"unit": unit, "gt": gt, "ge": ge, "lt": lt, "le": le, "doc": doc}
    if default_factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


class _UniqueKeyLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses a mapping with a key twice (plain YAML keeps the last
    one without a word, so an edit further down silently wins)."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
        seen: set = set()
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":  # `<<: *base`: merged keys may be
                continue  # overridden by the mapping's own (YAML's merge rule)
            key = self.construct_object(key_node, deep=True)
            try:
                dup = key in seen
            except TypeError:  # an unhashable key: the base class reports it
                break
            if dup:
                raise yaml.constructor.ConstructorError(
                    None, None, f"key {key!r} appears twice in one mapping", key_node.start_mark
                )
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


# YAML 1.1 (PyYAML) reads ``1e-4``, ``1e12`` and ``1.5e3`` as strings: its floats need a dot and
# a signed exponent (``1.0e-4``, ``1.5e+3``).
# People write them as YAML 1.2 and JSON read them, as numbers: so does this loader.
_UniqueKeyLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


def load_yaml(path: str | Path) -> Any:
    """Read a YAML file, turning every failure into a one-line :class:`ConfigError`."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(str(path), "", "file not found") from None
    except OSError as exc:
        raise ConfigError(str(path), "", f"cannot be read ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(
            str(path), "", f"cannot be read: not UTF-8 text (byte {exc.start})"
        ) from None
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)  # a SafeLoader subclass
    except RecursionError:
        raise ConfigError(str(path), "", "invalid YAML: nested too deeply") from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "?"
        raise ConfigError(str(path), "", f"invalid YAML at {where}: {exc.problem}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(str(path), "", f"invalid YAML: {exc}") from None


def load_file(cls: type[T], path: str | Path, root_key: str | None = None) -> T:
    """Load a YAML file into the configuration dataclass ``cls``.

    Args:
        cls: The configuration dataclass.
        path: The YAML file.
        root_key: If given, the file's top-level mapping must hold this one key.
    """
    data = load_yaml(path)
    if root_key is not None:
        if not isinstance(data, dict) or root_key not in data:
            raise ConfigError(str(path), root_key, "missing top-level key")
        others = sorted(str(k) for k in data if k != root_key)
        if others:  # ignored, a misplaced (mis-indented) section would be dropped unseen
            raise ConfigError(
                str(path), others[0], f"unknown top-level key; the file holds {root_key!r} only"
            )
        data = data[root_key]
    return from_dict(cls, data, source=str(path), key=root_key or "")


def from_dict(cls: type[T], data: Any, source: str, key: str = "") -> T:
    """Build ``cls`` from a plain mapping, validating as described in the module docstring."""
    return _convert(cls, data, source, key, None)


def to_dict(obj: Any) -> Any:
    """The plain (YAML/JSON-ready) form of a configuration object."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple | list):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


def _join(key: str, sub: str | int) -> str:
    if isinstance(sub, int):
        return f"{key}[{sub}]"
    return f"{key}.{sub}" if key else sub


def _type_name(tp: Any) -> str:
    if tp is float:
        return "a number"
    if tp is int:
        return "an integer"
    if tp is bool:
        return "true or false"
    if tp is str:
        return "a string"
    if dataclasses.is_dataclass(tp):
        return "a mapping"
    origin = get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in get_args(tp))
    if origin in (list, tuple):
        args = get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            return f"a list of {len(args)} values"
        return "a list"
    if origin is dict:
        return "a mapping"
    return str(tp)


def _describe(value: Any) -> str:
    if value is None:
        return "nothing (null)"
    if isinstance(value, bool):
        return f"{str(value).lower()}"
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, str):
        if len(value) > 60:  # (a whole text file read as one string: its start says enough)
            return f"a string of {len(value)} characters, {value[:40]!r}…"
        return f"the string {value!r}"
    return repr(value)


def _as_float(value: int | float, source: str, key: str) -> float:
    try:
        return float(value)
    except OverflowError:  # an integer of hundreds of digits
        raise ConfigError(source, key, "expected a number, got an integer too large") from None


def _check_range(value: float, meta: dict[str, Any], source: str, key: str) -> None:
    unit = f" {meta['unit']}" if meta.get("unit") else ""
    if not math.isfinite(value):
        raise ConfigError(source, key, f"expected a finite number{unit}, got {value!r}")
    for bound, ok, word in (
        ("gt", lambda v, b: v > b, ">"),
        ("ge", lambda v, b: v >= b, ">="),
        ("lt", lambda v, b: v < b, "<"),
        ("le", lambda v, b: v <= b, "<="),
    ):
        b = meta.get(bound)
        if b is not None and not ok(value, b):
            raise ConfigError(source, key, f"expected a number {word} {b:g}{unit}, got {value:g}")


_BOUNDS = (
    ("gt", lambda v, b: v > b, ">"),
    ("ge", lambda v, b: v >= b, ">="),
    ("lt", lambda v, b: v < b, "<"),
    ("le", lambda v, b: v <= b, "<="),
)


@functools.cache
def _bounded_fields(
    cls: type,
) -> tuple[tuple[str, tuple[tuple[str, Any, str, float], ...], str, bool], ...]:
    """``(field, ((bound, test, word, limit), …), unit, allows None)`` of each field of ``cls``
    that has a range (computed once per class: params are made on the control path)."""
    out = []
    for f in dataclasses.fields(cls):
        tests = tuple(
            (b, ok, word, f.metadata[b]) for b, ok, word in _BOUNDS if f.metadata.get(b) is not None
        )
        if tests:
            # a `float` field (not `float | None`) holding None ran as NaN, or as a TypeError
            optional = f.default is None or "None" in str(f.type) or "Optional" in str(f.type)
            out.append((f.name, tests, f.metadata.get("unit", ""), optional))
    return tuple(out)


def _check_number(cls: str, name: str, v: Any, tests: tuple, unit: str) -> None:
    unit = f" {unit}" if unit else ""
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise InvalidInput(f"{cls}.{name}: expected a number{unit}, got {v!r}")
    try:
        x = float(v)
    except OverflowError:  # an integer of hundreds of digits
        raise InvalidInput(
            f"{cls}.{name}: expected a number{unit}, got an integer too large"
        ) from None
    if not math.isfinite(x):
        raise InvalidInput(f"{cls}.{name}: expected a finite number{unit}, got {v!r}")
    for _, ok, word, b in tests:
        if not ok(x, b):
            raise InvalidInput(f"{cls}.{name}: expected a number {word} {b:g}{unit}, got {x:g}")


@functools.cache
def _typed_fields(cls: type) -> tuple[tuple[str, str, Any], ...]:
    """``(field, kind, what)`` of each field of ``cls`` whose type a value from Python can miss
    without a range to catch it: ``("literal", choices)``, ``("bool", None)``, ``("int", None)``
    and ``("dataclass", class)`` (computed once per class)."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if get_origin(tp) is Literal:
            out.append((f.name, "literal", get_args(tp)))
        elif tp is bool:
            out.append((f.name, "bool", None))
        elif tp is int:
            out.append((f.name, "int", None))
        elif dataclasses.is_dataclass(tp):
            out.append((f.name, "dataclass", tp))
    return tuple(out)


class FieldProblem(InvalidInput):
    """A parameter built from Python fails a check the loader would have named by its key:
    ``field`` is that key (dotted, from the class), ``expected`` the loader's words."""

    def __init__(self, cls: str, field: str, expected: str) -> None:
        super().__init__(f"{cls}.{field}: {expected}")
        self.field = field
        self.expected = expected


def check_bounds(obj: Any) -> None:
    """Raise :class:`~i2snake.errors.InvalidInput` if the dataclass ``obj``, built from Python,
    holds what its file would be refused for: a field that :func:`param` gives a range holding
    anything but numbers within it (a number, or a tuple/list/array of them; ``None`` where the
    field allows it) — not finite, out of range, or not a number at all (a bool, a text); a
    ``Literal`` field holding none of its choices (``error="Twist"`` ran as ``"pose"``); a
    ``bool`` or ``int`` field holding another type; a nested parameters field holding something
    else; or a failed cross-field check (``_problems``).  The last four raise
    :class:`FieldProblem`, which the loader turns back into its own error naming the key."""
    cls = type(obj)
    for name, tests, unit, optional in _bounded_fields(cls):
        v = getattr(obj, name)
        if v is None and optional:
            continue
        if isinstance(v, (tuple, list)):
            for x in v:
                _check_number(cls.__name__, name, x, tests, unit)
        elif isinstance(v, np.ndarray):
            for x in v.ravel().tolist():
                _check_number(cls.__name__, name, x, tests, unit)
        else:
            _check_number(cls.__name__, name, v, tests, unit)
    for name, kind, what in _typed_fields(cls):
        v = getattr(obj, name)
        if kind == "literal":
            # (by type too: False == 0 and True == 1, but neither is the choice 0 or 1)
            ok = any(type(v) is type(a) and v == a for a in what)
            expected = "one of " + ", ".join(repr(a) for a in what)
        elif kind == "bool":
            ok, expected = isinstance(v, bool | np.bool_), "true or false"
        elif kind == "int":
            ok = isinstance(v, int | np.integer) and not isinstance(v, bool)
            expected = "an integer"
        else:
            ok, expected = isinstance(v, what), f"a {what.__name__}"
        if not ok:
            raise FieldProblem(cls.__name__, name, f"expected {expected}, got {v!r}")
    problems = getattr(obj, "_problems", None)
    if problems is not None:
        for sub, expected in problems():
            raise FieldProblem(cls.__name__, sub, expected)


def _convert(tp: Any, value: Any, source: str, key: str, meta: dict[str, Any] | None) -> Any:
    meta = meta or {}
    origin = get_origin(tp)
    args = get_args(tp)

    # X | None
    if origin in (typing.Union, types.UnionType):
        non_none = [a for a in args if a is not type(None)]
        if value is None and len(non_none) < len(args):
            return None
        if len(non_none) == 1:
            return _convert(non_none[0], value, source, key, meta)
        raise TypeError(f"unsupported union {tp}")

    if dataclasses.is_dataclass(tp):
        return _convert_dataclass(tp, value, source, key)

    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(source, key, f"expected a number, got {_describe(value)}")
        value = _as_float(value, source, key)
        _check_range(value, meta, source, key)
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, key, f"expected an integer, got {_describe(value)}")
        _check_range(_as_float(value, source, key), meta, source, key)
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(source, key, f"expected true or false, got {_describe(value)}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(source, key, f"expected a string, got {_describe(value)}")
        return value
    if origin is Literal:
        if value not in args:
            raise ConfigError(source, key, f"expected {_type_name(tp)}, got {_describe(value)}")
        return value
    if origin in (list, tuple):
        if not isinstance(value, list | tuple):
            raise ConfigError(source, key, f"expected {_type_name(tp)}, got {_describe(value)}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise ConfigError(
                    source, key, f"expected a list of {len(args)} values, got {len(value)}"
                )
            items = [
                _convert(a, v, source, _join(key, i), meta)
                for i, (a, v) in enumerate(zip(args, value, strict=True))
            ]
        else:
            item_tp = args[0] if args else Any
            items = [_convert(item_tp, v, source, _join(key, i), meta) for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(source, key, f"expected a mapping, got {_describe(value)}")
        val_tp = args[1] if len(args) == 2 else Any
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise ConfigError(source, key, f"expected string keys, got {k!r}")
            out[k] = _convert(val_tp, v, source, _join(key, k), meta)
        return out
    if tp is Any:
        return value
    raise TypeError(f"unsupported configuration type {tp!r} at {key}")


def _convert_dataclass(cls: Any, value: Any, source: str, key: str) -> Any:
    if value is None:
        value = {}
    if not isinstance(value, dict):
        raise ConfigError(source, key, f"expected a mapping, got {_describe(value)}")
    # fields marked internal (e.g. the file a configuration came from) are not for users
    fields = {
        f.name: f for f in dataclasses.fields(cls) if f.init and not f.metadata.get("internal")
    }
    unknown = [k for k in value if k not in fields]
    if unknown:
        raise ConfigError(
            source,
            _join(key, str(unknown[0])),
            f"unknown key; valid keys here: {', '.join(sorted(fields))}",
        )
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for name, f in fields.items():
        sub = _join(key, name)
        if name in value:
            kwargs[name] = _convert(hints[name], value[name], source, sub, dict(f.metadata))
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(source, sub, f"missing required key ({_type_name(hints[name])})")
    try:
        obj = cls(**kwargs)
    except FieldProblem as e:  # a class that checks itself (check_bounds) found it first
        raise ConfigError(source, _join(key, e.field) if e.field else key, e.expected) from None
    problems = getattr(obj, "_problems", None)
    if problems is not None:
        for sub, expected in problems():
            raise ConfigError(source, _join(key, sub) if sub else key, expected)
    return obj

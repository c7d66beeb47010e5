"""Strict typed decoding of plain mappings into frozen dataclasses, and its one error.

Config sections, the scenario file and every market message go through
:func:`from_mapping`, so an unknown key, a missing key or a wrong type is reported the same
way: one :class:`InputError` that names the dotted field.
"""
from __future__ import annotations

import dataclasses
import functools
import logging
import math
import types
import typing


class InputError(ValueError):
    """Bad input: a config key, a scenario field, a table file, a CLI flag, a message."""

    def __init__(self, field: str, problem: str):
        super().__init__(f'{field}: {problem}')
        self.field = field
        self.problem = problem


def from_mapping(cls, data, prefix: str, partial: bool = True):
    """Build dataclass ``cls`` from ``data``; fields absent keep defaults when ``partial``."""
    if not isinstance(data, dict):
        raise InputError(prefix, f'expected a mapping, got {type(data).__name__}')
    hints, fields = _shape(cls)
    names = set(hints)
    for key in data:
        if key not in names:
            raise InputError(_dotted(prefix, key),
                             f'unknown key (known: {", ".join(sorted(names))})')
    values = {}
    for f in fields:
        name = _dotted(prefix, f.name)
        if f.name in data:
            values[f.name] = coerce(data[f.name], hints[f.name], name)
        elif not partial or (f.default is dataclasses.MISSING
                             and f.default_factory is dataclasses.MISSING):
            raise InputError(name, 'missing')
    try:
        return cls(**values)
    except InputError:
        raise
    except (TypeError, ValueError) as error:
        raise InputError(prefix, str(error)) from None


def _dotted(prefix: str, key) -> str:
    return f'{prefix}.{key}' if prefix else str(key)


@functools.lru_cache(maxsize=None)
def _shape(cls):
    """Type hints and fields of a dataclass (looked up once: every message needs them)."""
    fields = dataclasses.fields(cls)
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in fields}, fields


def coerce(value, hint, name: str):
    """Check ``value`` against a simple type hint, converting lists to tuples."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        last = None
        for candidate in inner:
            try:
                return coerce(value, candidate, name)
            except InputError as error:
                last = error
        raise last
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise InputError(name, f'expected a list, got {type(value).__name__}')
        item = args[0]
        return tuple(coerce(v, item, f'{name}[{i}]') for i, v in enumerate(value))
    if dataclasses.is_dataclass(hint):
        return from_mapping(hint, value, name, partial=False)
    if hint is bool:
        if not isinstance(value, bool):
            raise InputError(name, f'expected true or false, got {value!r}')
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(name, f'expected an integer, got {value!r}')
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(name, f'expected a number, got {value!r}')
        try:
            number = float(value)
        except OverflowError:
            number = math.inf
        if not math.isfinite(number):
            raise InputError(name, f'expected a finite number, got {value!r:.40}')
        return number
    if hint is str:
        if not isinstance(value, str):
            raise InputError(name, f'expected a string, got {value!r}')
        return value
    raise TypeError(f'unsupported field type {hint!r} for {name}')


def require(condition: bool, field: str, problem: str) -> None:
    if not condition:
        raise InputError(field, problem)


def ignore_unknown(data: dict, known, field: str) -> dict:
    """``data`` without the keys a reader of an interchange document does not know, each
    dropped with a warning (any writer may add fields; configuration files, read with
    :func:`from_mapping`, refuse them instead)."""
    unknown = sorted(str(key) for key in data if key not in known)
    if unknown:
        logging.getLogger('replanner').warning(
            '%s: ignoring fields this reader does not know: %s', field, ', '.join(unknown))
    return {key: value for key, value in data.items() if key in known}

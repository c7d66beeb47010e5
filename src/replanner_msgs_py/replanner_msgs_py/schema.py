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
    converters, fields = _shape(cls)
    for key in data:
        if key not in converters:
            raise InputError(_dotted(prefix, key),
                             f'unknown key (known: {", ".join(sorted(converters))})')
    values = {}
    for f in fields:
        if f.name in data:
            values[f.name] = converters[f.name](data[f.name], _dotted(prefix, f.name))
        elif not partial or (f.default is dataclasses.MISSING
                             and f.default_factory is dataclasses.MISSING):
            raise InputError(_dotted(prefix, f.name), 'missing')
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
    """The converter of each field of a dataclass, and its fields (built once: every
    message needs them)."""
    fields = dataclasses.fields(cls)
    hints = typing.get_type_hints(cls)
    return {f.name: _converter(hints[f.name]) for f in fields}, fields


@functools.lru_cache(maxsize=None)
def _converter(hint):
    """A function ``(value, name) -> value`` that checks ``value`` against a simple type
    hint ``hint``, converting lists to tuples."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return _union([_converter(a) for a in typing.get_args(hint) if a is not type(None)],
                      type(None) in typing.get_args(hint))
    if origin is tuple:
        return _tuple_of(_converter(typing.get_args(hint)[0]))
    if dataclasses.is_dataclass(hint):
        return lambda value, name: from_mapping(hint, value, name, partial=False)
    simple = {bool: _bool, int: _int, float: _float, str: _str}.get(hint)
    if simple is None:
        raise TypeError(f'unsupported field type {hint!r}')
    return simple


def _union(candidates, optional: bool):
    def convert(value, name):
        if value is None and optional:
            return None
        last = None
        for candidate in candidates:
            try:
                return candidate(value, name)
            except InputError as error:
                last = error
        raise last
    return convert


def _tuple_of(item):
    def convert(value, name):
        if not isinstance(value, (list, tuple)):
            raise InputError(name, f'expected a list, got {type(value).__name__}')
        try:
            return tuple([item(v, name) for v in value])
        except InputError:
            for i, v in enumerate(value):     # again, to name the item that is wrong
                item(v, f'{name}[{i}]')
            raise
    return convert


def _bool(value, name):
    if not isinstance(value, bool):
        raise InputError(name, f'expected true or false, got {value!r}')
    return value


def _int(value, name):
    if isinstance(value, bool) or not isinstance(value, int):
        raise InputError(name, f'expected an integer, got {value!r}')
    return value


def _float(value, name):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(name, f'expected a number, got {value!r}')
    try:
        number = float(value)
    except OverflowError:
        number = math.inf
    if not math.isfinite(number):
        raise InputError(name, f'expected a finite number, got {value!r:.40}')
    return number


def _str(value, name):
    if not isinstance(value, str):
        raise InputError(name, f'expected a string, got {value!r}')
    return value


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

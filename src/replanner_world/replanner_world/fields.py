"""Reading config and scenario files, and writing files atomically."""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import yaml

from replanner_msgs_py.schema import InputError


def _read_text(path) -> str:
    try:
        return Path(path).read_text()
    except (OSError, UnicodeDecodeError) as error:
        reason = getattr(error, 'strerror', None) or error
        raise InputError(str(path), f'cannot read: {reason}') from None


def _mapping(data, path, kind: str) -> dict:
    if not isinstance(data, dict):
        raise InputError(str(path), f'expected a {kind} mapping at the top level')
    return data


def read_yaml(path) -> dict:
    """Read a YAML mapping; unreadable or malformed files name the path as the field."""
    text = _read_text(path)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        mark = getattr(error, 'problem_mark', None)
        where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark else ''
        problem = getattr(error, 'problem', None) or 'unparsable'
        raise InputError(str(path), f'not valid YAML{where}: {problem}') from None
    return _mapping(data, path, 'YAML')


def read_json(path) -> dict:
    """Read a JSON object; unreadable or malformed files name the path as the field."""
    text = _read_text(path)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as error:
        raise InputError(str(path), f'not valid JSON: {error}') from None
    return _mapping(data, path, 'JSON')


def ros_parameters(data: dict, path) -> dict:
    """The ``ros__parameters`` block of a ROS 2 parameter file with exactly one node key."""
    if len(data) != 1:
        raise InputError(str(path), 'expected one node key holding ros__parameters')
    (node, block), = data.items()
    if not isinstance(block, dict) or set(block) != {'ros__parameters'}:
        raise InputError(f'{node}', 'expected exactly the key ros__parameters')
    params = block['ros__parameters']
    if not isinstance(params, dict):
        raise InputError(f'{node}.ros__parameters', 'expected a mapping')
    return params


class Staged:
    """A file written under a temporary sibling name (``tmp``) and renamed over ``path`` by
    :meth:`commit`, whole; :meth:`abandon` deletes it. A crash leaves the old file (or
    nothing) at ``path``, never half a file."""

    def __init__(self, path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, self.tmp = tempfile.mkstemp(dir=self.path.parent, prefix=f'.{self.path.name}.',
                                        suffix='.tmp')
        os.close(fd)

    def commit(self) -> None:
        os.chmod(self.tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual mode
        os.replace(self.tmp, self.path)

    def abandon(self) -> None:
        Path(self.tmp).unlink(missing_ok=True)


def atomic_write(path, write) -> None:
    """Write through ``write(file_path)`` into a temporary sibling, then rename over ``path``.

    A crash or an error leaves the old file (or nothing) in place, never half a file.
    """
    staged = Staged(path)
    try:
        write(staged.tmp)
        staged.commit()
    except BaseException:
        staged.abandon()
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_json(path, data) -> None:
    def dump(tmp):
        with open(tmp, 'w') as handle:
            json.dump(data, handle, indent=1, sort_keys=False)
            handle.write('\n')
    atomic_write(path, dump)

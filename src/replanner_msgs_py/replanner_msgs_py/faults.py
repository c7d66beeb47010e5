"""Message faults and UAV kills, one model for the in-process network and the ROS nodes.

A :class:`FaultModel` decides, for each delivery of a message to one receiver, whether it
is lost, delivered twice, or held back so that later messages overtake it. The in-process
network applies it to every delivery; a ROS node applies it to every message it receives.
Both draw from a seeded generator, so an in-process mission with the same fault seed is
the same mission. A :class:`Kill` makes a UAV die for good at a given step, after a given
number of deliveries of that step (so that it can land in the middle of a market session).
"""
from __future__ import annotations

import re
from dataclasses import asdict, dataclass

import numpy as np

from .schema import InputError, require

REORDER_DELAY = 0.05
"""Longest extra delay (seconds) of a held-back or duplicated copy."""


@dataclass(frozen=True)
class FaultModel:
    loss: float = 0.0
    """Probability that a delivery is lost."""
    duplicate: float = 0.0
    """Probability that a delivery arrives twice (the copy a little later)."""
    reorder: float = 0.0
    """Probability that a delivery is held back, so that later ones overtake it."""

    def __post_init__(self):
        for name in ('loss', 'duplicate', 'reorder'):
            value = getattr(self, name)
            require(0.0 <= value < 1.0, f'faults.{name}', f'must be in [0, 1), got {value}')

    @property
    def active(self) -> bool:
        return bool(self.loss or self.duplicate or self.reorder)

    def describe(self) -> str:
        return ','.join(f'{k}={v:g}' for k, v in asdict(self).items())


def parse_faults(text: str) -> FaultModel:
    """``loss=P,duplicate=P,reorder=P`` (any subset, any order; empty: no faults)."""
    values = {}
    for part in filter(None, (p.strip() for p in text.split(','))):
        name, sep, number = part.partition('=')
        if not sep or name not in FaultModel.__dataclass_fields__:
            raise InputError('faults', f'expected loss=P, duplicate=P or reorder=P, got {part!r}')
        if name in values:
            raise InputError(f'faults.{name}', 'given twice')
        try:
            values[name] = float(number)
        except ValueError:
            raise InputError(f'faults.{name}', f'expected a probability, got {number!r}') from None
    return FaultModel(**values)


@dataclass(frozen=True)
class Kill:
    """UAV ``uav`` dies at step ``step`` after ``after`` deliveries of that step."""

    uav: int
    step: int
    after: int = 0

    def describe(self) -> str:
        return f'{self.uav}@{self.step}+{self.after}'


KILL_FORMAT = re.compile(r'^(\d{1,6})@(\d{1,6})(?:\+(\d{1,9}))?$')


def parse_kill(text: str) -> Kill:
    """``U@S`` or ``U@S+M``."""
    match = KILL_FORMAT.match(text.strip())
    if match is None:
        raise InputError('kill', f'expected U@S or U@S+M (whole numbers), got {text!r}')
    uav, step, after = match.groups()
    return Kill(int(uav), int(step), int(after or 0))


class FaultInjector:
    """The fate of each delivery under a :class:`FaultModel`, from a seeded generator."""

    def __init__(self, model: FaultModel, seed: int):
        self.model = model
        self.rng = np.random.default_rng([seed, 0xFA17])
        self.counts = {'lost': 0, 'duplicated': 0, 'reordered': 0}

    def fate(self) -> tuple[float, ...]:
        """Extra delays (seconds) of the copies to deliver: () lost, (0.0,) on time."""
        m = self.model
        if not m.active:
            return (0.0,)
        draw = self.rng.random(4)
        if draw[0] < m.loss:
            self.counts['lost'] += 1
            return ()
        delay = 0.0
        if draw[1] < m.reorder:
            self.counts['reordered'] += 1
            delay = float(draw[3]) * REORDER_DELAY
        if draw[2] < m.duplicate:
            self.counts['duplicated'] += 1
            return (delay, delay + float(draw[3]) * REORDER_DELAY + 1e-4)
        return (delay,)

"""Exploration schedules: epsilon as a function of the episode number.

An agent keeps an episode counter and asks its schedule for epsilon at the start of each
episode (`agent.end_episode()` advances it). Schedules are small frozen dataclasses, so a
run's configuration prints and compares plainly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol


class Schedule(Protocol):
    def __call__(self, episode: int) -> float: ...


@dataclass(frozen=True, slots=True)
class Constant:
    """The same value in every episode."""

    value: float

    def __call__(self, episode: int) -> float:
        return self.value


@dataclass(frozen=True, slots=True)
class LinearSchedule:
    """From `start` at episode 0 to `end` at episode `duration`, then `end` for ever."""

    start: float
    end: float
    duration: int

    def __call__(self, episode: int) -> float:
        if self.duration <= 0 or episode >= self.duration:
            return self.end
        fraction = max(episode, 0) / self.duration
        return self.start + fraction * (self.end - self.start)


@dataclass(frozen=True, slots=True)
class ExponentialSchedule:
    """`start * decay ** episode`, never below `end`."""

    start: float
    end: float
    decay: float

    def __call__(self, episode: int) -> float:
        return max(self.end, self.start * math.pow(self.decay, max(episode, 0)))


def make_schedule(kind: str, start: float, end: float, episodes: int) -> Schedule:
    """`linear` over `episodes`, or `exponential` reaching `end` after `episodes`."""
    if kind == "linear":
        return LinearSchedule(start, end, episodes)
    if kind == "exponential":
        if start <= 0 or end <= 0 or episodes <= 0:
            return Constant(end)
        return ExponentialSchedule(start, end, math.pow(end / start, 1.0 / episodes))
    if kind == "constant":
        return Constant(start)
    raise ValueError(f"unknown schedule {kind!r}: linear, exponential or constant")

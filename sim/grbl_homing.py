"""The homing cycle of GRBL 1.1h, planned as timed phases per axis, for a given build.

A build homes its cycles one after the other (``HOMING_CYCLE_0``, ``_1``, ... in
``config.h``): the stock build Z, then X and Y together; a one-switch turntable needs a build
that homes X alone. Each cycle runs four phases, each one planner block for all of its axes:
search towards the switches (positive, as ``$23=0`` asks) over 1.5 x the largest ``$13x`` of
the cycle's axes (every axis the same distance) at the seek rate ``$25``; pull off ``$27`` at
``$25``; locate within 5 x ``$27`` at the feed rate ``$24``; pull off ``$27`` again. An axis
stops the instant its switch closes while the block goes on for the others, so a phase lasts
until the last switch closes; the block's speed and acceleration are capped so that no axis
exceeds its ``$11x`` and ``$12x``, which makes an X+Y search as slow as the slower axis
allows. Every phase is followed by the debounce delay ``$26`` (ms). A switch not found is
``ALARM:9`` (after the whole search), a switch still closed after a pull-off ``ALARM:8``.
Without a forced origin the homed axes end at MPos -``$27``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sim.motion import Chain, Cut, Rest, Trapezoid

SEARCH_SCALAR = 1.5
LOCATE_SCALAR = 5.0
STOCK_BUILD: tuple[tuple[str, ...], ...] = (("Z",), ("X", "Y"))
ONE_AXIS_BUILD: tuple[tuple[str, ...], ...] = (("X",),)
BUILDS = {"stock": STOCK_BUILD, "x-only": ONE_AXIS_BUILD}

Piece = Trapezoid | Cut | Rest


@dataclass(frozen=True)
class Switch:
    """A limit switch, closed while the axis's physical position lies in ``[at, at + width)``;
    on a rotary axis (``period`` 360) that repeats every turn."""

    at: float
    width: float = 1.0
    period: float | None = None

    def _offset(self, x: float) -> float:
        d = x - self.at
        return d % self.period if self.period else d

    def pressed(self, x: float) -> bool:
        """Whether the switch is closed with the axis at ``x``."""
        return 0.0 <= self._offset(x) < self.width

    def ahead(self, x: float) -> float:
        """Positive travel from ``x`` until the switch closes (0 if it is closed; inf if it
        lies behind a linear axis)."""
        if self.pressed(x):
            return 0.0
        if self.period:
            return self.period - self._offset(x)
        return -self._offset(x) if self._offset(x) < 0 else float("inf")

    def edge(self, x: float, sign: float) -> float:
        """Travel from ``x`` in direction ``sign`` (+1 or -1) until the switch closes or, if
        it is closed, opens; inf if it never does."""
        d = self._offset(x)
        if self.pressed(x):
            return self.width - d if sign > 0 else d + 1e-9
        if sign > 0:
            return self.ahead(x)
        if self.period:
            return d - self.width + 1e-9
        return d - self.width + 1e-9 if d >= self.width else float("inf")


@dataclass(frozen=True)
class HomingPlan:
    """The plate's (X) motion through the whole cycle, its length in simulated seconds, the
    alarm it ends in (None: homed) and where the Y and Z axes end (mm)."""

    plate: Chain
    duration: float
    alarm: int | None
    aux: dict[str, float]


def block_moves(distances: dict[str, float], rate_per_min: float, s: dict[int, float],
                starts: dict[str, float]) -> dict[str, Trapezoid]:
    """One homing block moving each axis ``distances[a]`` (signed) from ``starts[a]``: GRBL
    asks ``rate x sqrt(n)`` along the block (every axis at ``rate`` if the distances are
    equal) and the planner caps it, and the acceleration, by each axis's ``$11x``/``$12x``."""
    length = math.sqrt(sum(d * d for d in distances.values()))
    units = {a: abs(d) / length for a, d in distances.items()}
    speed = rate_per_min / 60.0 * math.sqrt(len(distances))
    accel = math.inf
    for a, u in units.items():
        i = "XYZ".index(a)
        speed = min(speed, s[110 + i] / 60.0 / u)
        accel = min(accel, s[120 + i] / u)
    return {a: Trapezoid(starts[a], starts[a] + d, speed * units[a], accel * units[a])
            for a, d in distances.items()}


def _cycle(axes: tuple[str, ...], where: dict[str, float], switches: dict[str, Switch | None],
           s: dict[int, float]) -> tuple[dict[str, list[Piece]], int | None]:
    """One homing cycle's moves and rests per axis; stops at the first failing phase."""
    pulloff, debounce = s[27], s[26] / 1000.0
    pieces: dict[str, list[Piece]] = {a: [] for a in axes}
    where = dict(where)
    search = SEARCH_SCALAR * max(s[130 + "XYZ".index(a)] for a in axes)
    for travel, rate in (({a: search for a in axes}, s[25]),
                         ({a: LOCATE_SCALAR * pulloff for a in axes}, s[24])):
        moves = block_moves(travel, rate, s, where)
        reach = {a: switches[a].ahead(where[a]) if switches.get(a) is not None else math.inf
                 for a in axes}
        if any(reach[a] > travel[a] for a in axes):
            for a in axes:
                piece = Cut(moves[a], reach[a]) if reach[a] <= travel[a] else moves[a]
                pieces[a].append(piece)
            length = max(moves[a].duration for a in axes)
            for a in axes:
                pieces[a].append(Rest(pieces[a][-1].target, length - pieces[a][-1].duration))
            return pieces, 9
        cuts = {a: Cut(moves[a], reach[a]) for a in axes}
        length = max(c.duration for c in cuts.values())
        for a in axes:
            pieces[a] += [cuts[a], Rest(cuts[a].target, length - cuts[a].duration + debounce)]
        backs = block_moves({a: -pulloff for a in axes}, s[25], s,
                            {a: cuts[a].target for a in axes})
        for a in axes:
            pieces[a] += [backs[a], Rest(backs[a].target, debounce)]
            where[a] = backs[a].target
        if any(switches.get(a) is not None and switches[a].pressed(where[a]) for a in axes):
            return pieces, 8
    return pieces, None


def _length(pieces: list[Piece]) -> float:
    return sum(p.duration for p in pieces)


def plan_homing(settings: dict[int, float], plate: float, switches: dict[str, Switch | None],
                aux: dict[str, float],
                build: tuple[tuple[str, ...], ...] = STOCK_BUILD) -> HomingPlan:
    """Plan ``$H`` of firmware homing ``build``'s cycles from the plate's physical angle
    ``plate`` (deg) and the Y and Z axes' physical positions ``aux`` (mm); ``switches`` per
    axis (None: no switch wired)."""
    plate_pieces: list[Piece] = []
    where = {"X": plate, **aux}
    t = 0.0
    for cycle in build:
        phases, alarm = _cycle(cycle, where, switches, settings)
        length = max(_length(p) for p in phases.values())
        where |= {a: p[-1].target for a, p in phases.items()}
        plate_pieces += phases.get("X", [Rest(where["X"], length)])
        t += length
        if alarm is not None:
            return HomingPlan(Chain(tuple(plate_pieces)), t, alarm,
                              {a: where[a] for a in aux})
    return HomingPlan(Chain(tuple(plate_pieces)), t, None, {a: where[a] for a in aux})

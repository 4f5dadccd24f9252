"""The homing cycle of GRBL 1.1h's default build, planned as timed phases per axis.

The default build homes Z, then X and Y together. Each axis searches towards its switch
(positive, as ``$23=0`` asks) for at most 1.5 x its max travel (``$13x``) at the seek rate
``$25`` and stops the instant the switch closes; pulls off ``$27`` at ``$25``; approaches again
at the feed rate ``$24`` for at most 5 x ``$27``; pulls off ``$27`` once more. Every move is
followed by the debounce delay ``$26`` (ms). A switch not found is ``ALARM:9``, a switch still
closed after a pull-off ``ALARM:8``. Without a forced origin the homed axes end at MPos -``$27``.
"""

from __future__ import annotations

from dataclasses import dataclass

from sim.motion import Chain, Cut, Rest, Trapezoid

SEARCH_SCALAR = 1.5
LOCATE_SCALAR = 5.0
CYCLES = (("Z",), ("X", "Y"))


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


@dataclass(frozen=True)
class HomingPlan:
    """The plate's (X) motion through the whole cycle, its length in simulated seconds, the
    alarm it ends in (None: homed) and where the Y and Z axes end (mm)."""

    plate: Chain
    duration: float
    alarm: int | None
    aux: dict[str, float]


def _axis_phases(x: float, switch: Switch | None, s: dict[int, float],
                 axis: int) -> tuple[list[Trapezoid | Cut | Rest], int | None]:
    """One axis's moves and debounce rests; stops at the first failing phase."""
    seek, feed = s[25] / 60.0, s[24] / 60.0
    accel, pulloff = s[120 + axis], s[27]
    debounce = s[26] / 1000.0
    pieces: list[Trapezoid | Cut | Rest] = []
    for travel, rate in ((SEARCH_SCALAR * s[130 + axis], seek),
                         (LOCATE_SCALAR * pulloff, feed)):
        reach = switch.ahead(x) if switch is not None else float("inf")
        approach = Trapezoid(x, x + travel, rate, accel)
        if reach > travel:
            pieces.append(approach)
            return pieces, 9
        cut = Cut(approach, reach)
        pieces += [cut, Rest(cut.target, debounce)]
        back = Trapezoid(cut.target, cut.target - pulloff, seek, accel)
        pieces += [back, Rest(back.target, debounce)]
        x = back.target
        if switch is not None and switch.pressed(x):
            return pieces, 8
    return pieces, None


def _length(pieces: list[Trapezoid | Cut | Rest]) -> float:
    return sum(p.duration for p in pieces)


def plan_homing(settings: dict[int, float], plate: float, switches: dict[str, Switch | None],
                aux: dict[str, float]) -> HomingPlan:
    """Plan ``$H`` from the plate's physical angle ``plate`` (deg) and the Y and Z axes'
    physical positions ``aux`` (mm); ``switches`` per axis (None: no switch wired)."""
    plate_pieces: list[Trapezoid | Cut | Rest] = []
    aux = dict(aux)
    t = 0.0
    for cycle in CYCLES:
        phases = {}
        for name in cycle:
            start = plate if name == "X" else aux[name]
            phases[name] = _axis_phases(start, switches.get(name), settings, "XYZ".index(name))
        length = max(_length(p) for p, _ in phases.values())
        aux |= {n: p[-1].target for n, (p, _) in phases.items() if n != "X" and p}
        if "X" in phases:
            pieces = phases["X"][0]
            plate_pieces += pieces
            plate = pieces[-1].target
            plate_pieces.append(Rest(plate, length - _length(pieces)))
        else:
            plate_pieces.append(Rest(plate, length))
        t += length
        alarms = [a for _, a in phases.values() if a is not None]
        if alarms:
            return HomingPlan(Chain(tuple(plate_pieces)), t, alarms[0], aux)
    return HomingPlan(Chain(tuple(plate_pieces)), t, None, aux)

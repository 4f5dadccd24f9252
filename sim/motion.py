"""Motion profiles of the simulated turntable axis, in simulated seconds and degrees."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Trapezoid:
    """A rest-to-rest move from ``start`` to ``target`` (deg) with peak speed ``vmax`` (deg/s)
    and acceleration ``accel`` (deg/s^2): accelerate, cruise, decelerate."""

    start: float
    target: float
    vmax: float
    accel: float

    @property
    def _sign(self) -> float:
        return 1.0 if self.target >= self.start else -1.0

    @property
    def _peak(self) -> float:
        d = abs(self.target - self.start)
        return min(self.vmax, math.sqrt(d * self.accel))

    @property
    def duration(self) -> float:
        """Seconds from start to standstill at the target."""
        d = abs(self.target - self.start)
        v = self._peak
        if v <= 0:
            return 0.0
        ramp = v / self.accel
        return 2 * ramp + (d - v * ramp) / v

    def time_to(self, distance: float) -> float:
        """Seconds until the axis has covered ``distance`` (deg, at most the move's length)."""
        d = abs(self.target - self.start)
        v, a = self._peak, self.accel
        x = min(max(distance, 0.0), d)
        if v <= 0:
            return 0.0
        ramp = v / a
        if x <= 0.5 * v * ramp:
            return math.sqrt(2 * x / a)
        if x <= d - 0.5 * v * ramp:
            return ramp + (x - 0.5 * v * ramp) / v
        return self.duration - math.sqrt(max(2 * (d - x) / a, 0.0))

    def state(self, t: float) -> tuple[float, float]:
        """Position (deg) and speed (deg/s, unsigned) ``t`` seconds after the start."""
        d = abs(self.target - self.start)
        v, a = self._peak, self.accel
        if v <= 0 or t >= self.duration:
            return self.target, 0.0
        t = max(t, 0.0)
        ramp = v / a
        cruise = (d - v * ramp) / v
        if t < ramp:
            s, speed = 0.5 * a * t * t, a * t
        elif t < ramp + cruise:
            s, speed = 0.5 * v * ramp + v * (t - ramp), v
        else:
            r = self.duration - t
            s, speed = d - 0.5 * a * r * r, a * r
        return self.start + self._sign * s, speed


@dataclass(frozen=True)
class Stop:
    """A deceleration to standstill from ``start`` (deg) at ``speed`` (deg/s) in direction
    ``sign`` (+1 or -1), as a feed hold does."""

    start: float
    speed: float
    sign: float
    accel: float

    @property
    def duration(self) -> float:
        """Seconds to standstill."""
        return self.speed / self.accel

    @property
    def target(self) -> float:
        """Where the axis comes to rest."""
        return self.start + self.sign * self.speed**2 / (2 * self.accel)

    def state(self, t: float) -> tuple[float, float]:
        """Position (deg) and speed (deg/s) ``t`` seconds after the hold."""
        t = min(max(t, 0.0), self.duration)
        return self.start + self.sign * (self.speed * t - 0.5 * self.accel * t * t), (
            self.speed - self.accel * t
        )


@dataclass(frozen=True)
class Cut:
    """A move that ends abruptly after ``distance`` (deg) of ``move``, as homing stops an axis
    the instant its switch closes."""

    move: Trapezoid
    distance: float

    @property
    def duration(self) -> float:
        """Seconds until the cut."""
        return self.move.time_to(self.distance)

    @property
    def target(self) -> float:
        """Where the axis stops."""
        return self.move.start + self.move._sign * min(self.distance,
                                                        abs(self.move.target - self.move.start))

    def state(self, t: float) -> tuple[float, float]:
        """Position (deg) and speed (deg/s) ``t`` seconds after the start."""
        if t >= self.duration:
            return self.target, 0.0
        return self.move.state(t)


@dataclass(frozen=True)
class Rest:
    """Standing still at ``position`` (deg) for ``duration`` seconds."""

    position: float
    duration: float

    @property
    def target(self) -> float:
        """Where the axis stands."""
        return self.position

    def state(self, t: float) -> tuple[float, float]:
        """Position and speed (0) at any time."""
        return self.position, 0.0


@dataclass(frozen=True)
class Chain:
    """Motions one after the other (the phases of a homing cycle)."""

    pieces: tuple[Trapezoid | Cut | Rest, ...]

    @property
    def duration(self) -> float:
        """Seconds of all pieces."""
        return sum(p.duration for p in self.pieces)

    @property
    def target(self) -> float:
        """Where the last piece ends."""
        return self.pieces[-1].target

    def state(self, t: float) -> tuple[float, float]:
        """Position (deg) and speed (deg/s) ``t`` seconds after the first piece began."""
        for piece in self.pieces:
            if t < piece.duration:
                return piece.state(t)
            t -= piece.duration
        return self.target, 0.0

"""Pairing color with depth messages by header time while a bag streams past.

A color message is paired with the depth message nearest to it in header time, if that
one lies within ``tolerance`` and was not already paired with an earlier color frame.
Messages arrive in the bag's receive order, so a color message is decided once the depth
stream has moved past its time plus the tolerance (no later depth can be nearer), or once
``window`` of receive time has gone by since it arrived (the depth stream stalled or
ended). Only messages inside that window are held, so memory does not grow with the bag.

Header times within one topic are expected to increase; a color message whose time is
not after the previous one is dropped and counted as out of order.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any


@dataclass
class _Msg:
    stamp: int  # header time, ns
    recv: int  # bag receive time, ns
    item: Any
    used: bool = False


@dataclass
class Pair:
    stamp: int  # the color message's header time, ns
    recv: int  # the color message's receive time, ns
    color: Any
    depth: Any
    offset_ns: int  # depth time - color time


@dataclass
class Pairer:
    tolerance_ns: int
    window_ns: int
    unpaired_color: int = 0
    out_of_order: int = 0
    paired: int = 0
    depth_seen: int = 0
    _colors: deque = field(default_factory=deque)
    _depths: deque = field(default_factory=deque)
    _last_depth_stamp: int | None = None
    _last_color_stamp: int | None = None
    _now: int = 0

    @property
    def unpaired_depth(self) -> int:
        """Depth messages never paired (counted once the stream is finished)."""
        return self.depth_seen - self.paired

    def add_color(self, stamp: int, recv: int, item: Any) -> list[Pair]:
        self._now = max(self._now, recv)
        if self._last_color_stamp is not None and stamp <= self._last_color_stamp:
            self.out_of_order += 1
            return self._resolve(final=False)
        self._last_color_stamp = stamp
        self._colors.append(_Msg(stamp, recv, item))
        return self._resolve(final=False)

    def add_depth(self, stamp: int, recv: int, item: Any) -> list[Pair]:
        self._now = max(self._now, recv)
        self.depth_seen += 1
        self._depths.append(_Msg(stamp, recv, item))
        if self._last_depth_stamp is None or stamp > self._last_depth_stamp:
            self._last_depth_stamp = stamp
        return self._resolve(final=False)

    def tick(self, recv: int) -> list[Pair]:
        """Another topic's message arrived: time has moved on."""
        self._now = max(self._now, recv)
        return self._resolve(final=False)

    def finish(self) -> list[Pair]:
        """The stream ended: decide every color message still waiting."""
        return self._resolve(final=True)

    def pending(self) -> int:
        return len(self._colors) + len(self._depths)

    def _resolve(self, final: bool) -> list[Pair]:
        out = []
        tol = self.tolerance_ns
        while self._colors:
            c = self._colors[0]
            passed = self._last_depth_stamp is not None and self._last_depth_stamp > c.stamp + tol
            if not (final or passed or self._now > c.recv + self.window_ns):
                break
            self._colors.popleft()
            best = None
            for d in self._depths:
                if not d.used and abs(d.stamp - c.stamp) <= tol and (best is None or abs(d.stamp - c.stamp) < abs(best.stamp - c.stamp)):
                    best = d
            if best is None:
                self.unpaired_color += 1
            else:
                best.used = True
                self.paired += 1
                out.append(Pair(c.stamp, c.recv, c.item, best.item, best.stamp - c.stamp))
        # forget depth messages no waiting or future color message can use
        oldest = self._colors[0].stamp if self._colors else self._last_color_stamp
        while self._depths:
            d = self._depths[0]
            useless = d.used or (oldest is not None and d.stamp < oldest - tol)
            stale = self._now > d.recv + 2 * self.window_ns
            if not (useless or stale):
                break
            self._depths.popleft()
        return out

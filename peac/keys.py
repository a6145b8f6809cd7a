"""The key columns every table shares: a frame is ``(scenario, instance, frame)`` everywhere."""

from __future__ import annotations

#: the columns naming one frame, in sort order
FRAME_KEYS = ["scenario", "instance", "frame"]
#: the columns naming one recorded instance
INSTANCE_KEYS = ["scenario", "instance"]

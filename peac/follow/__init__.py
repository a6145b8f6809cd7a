"""Closed-loop teammate following on the synthetic scenes: ``follow(run, out, ...)``.

world (scene, person path, robot, collisions) -> perception (the extract pipeline and a
trained method's score) -> tracker -> controller, per control step; metrics and plots per
run. docs/follow.md describes the loop and the figures.
"""

from peac.follow.runner import follow

__all__ = ["follow"]

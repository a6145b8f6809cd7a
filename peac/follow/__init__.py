"""Closed-loop teammate following on the synthetic scenes: ``follow(run, out, ...)``.

world (scene, person path, robot, collisions) -> perception (the extract pipeline and the
trained methods' scores) -> tracker -> controller, per control step, the methods of one
instance side by side (episodes); metrics and plots per run; the runner (the command) and
its ``peac reproduce`` stage. docs/follow.md describes the loop and the figures.
"""

from peac.follow.runner import follow

__all__ = ["follow"]

"""Bringing real recordings in: ROS bags to instances (``bag``), annotation files to ``boxes.csv`` (``labels``)."""

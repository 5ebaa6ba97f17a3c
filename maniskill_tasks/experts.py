"""The scripted expert under its former name: :class:`memory_manip.experts.WaypointExpert` (simulator-free)."""

from memory_manip.experts import WaypointExpert

__all__ = ["WaypointExpert"]

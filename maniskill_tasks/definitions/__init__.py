"""The Memory-Manip-Bench task definitions under their former name: :mod:`memory_manip`'s modules.

The definitions became the top-level package :mod:`memory_manip` (simulator-free, so the PyBullet
twin imports them without SAPIEN). ``maniskill_tasks.definitions.common``,
``from maniskill_tasks.definitions import find_soda`` and the like keep working: each name is the
very same module object as ``memory_manip.<name>``, so classes and dataclasses compare equal
whichever name imported them.
"""

import importlib
import sys

import memory_manip

for _name in (*memory_manip.TASK_MODULES, "common", "checks"):
    _module = importlib.import_module(f"memory_manip.{_name}")
    sys.modules[f"{__name__}.{_name}"] = _module
    globals()[_name] = _module
del _name, _module

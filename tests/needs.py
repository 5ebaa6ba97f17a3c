"""What a test module needs that a machine may lack (a simulator, a renderer), said once.

:func:`need` skips the calling module when ``module`` cannot be imported, naming why; under
``CI=true`` it fails instead (``tests/conftest.py`` turns every skip into a failure there), so a
CI run cannot pass with the 3D tests silently left out.
"""

from __future__ import annotations

import importlib
import os

import pytest


def on_ci() -> bool:
    """True under ``CI=true`` (or 1 / yes): CI must run every test."""
    return os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")


def need(module: str, why: str):
    """Import ``module`` for a test module, or skip it (fail it on CI) with the import error."""
    try:
        return importlib.import_module(module)
    except Exception as e:  # SAPIEN raises RuntimeError, not ImportError, without a Vulkan driver
        reason = (f"{module} cannot be imported ({type(e).__name__}: {e}); {why}. Install what it "
                  f"needs with `bash scripts/setup.sh`")
        if on_ci():
            raise RuntimeError(f"CI=true runs every test, and {reason}") from e
        pytest.skip(reason, allow_module_level=True)

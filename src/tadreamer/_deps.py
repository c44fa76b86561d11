"""Optional dependencies: checked once, required with an install hint (never imported at top level)."""

from __future__ import annotations

import importlib
import importlib.util
from types import ModuleType

from tadreamer.errors import MissingDependencyError


def is_available(module: str) -> bool:
    """True when ``module`` can be imported (without importing it)."""
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def require(module: str, *, extra: str, purpose: str) -> ModuleType:
    """Import an optional module or raise MissingDependencyError naming the extra to install.

    ``purpose`` completes "… is needed for {purpose}" so the user knows why.
    """
    try:
        return importlib.import_module(module)
    except ImportError:
        raise MissingDependencyError(
            f"the optional package '{module}' is needed for {purpose}; "
            f"install it with: pip install 'tadreamer[{extra}]'"
        ) from None

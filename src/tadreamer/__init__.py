"""tadreamer: language-guided navigation for terrestrial-aerial bimodal robots via video imagination.

Stages (each a function from typed artifacts to typed artifacts): imagine, reconstruct,
calibrate, plan, evaluate. Heavy model stacks are optional; ``import tadreamer`` stays light.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("tadreamer")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]

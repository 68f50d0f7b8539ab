"""warp_mppi: model predictive path integral control for underwater vehicles on NVIDIA Warp."""

from . import _wp  # noqa: F401  (configures Warp before any kernel module loads)
from .vehicles import Vehicle, rexrov2

__all__ = ["Vehicle", "rexrov2"]
__version__ = "0.1.0"

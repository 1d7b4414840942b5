"""rtdsst: real-time dynamic substructuring shaking-table tests of ESS systems."""

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("rtdsst")
except PackageNotFoundError:  # running from a source tree without install
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]

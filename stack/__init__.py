"""antfield: IACO/IAPF navigation over a Zenoh process graph."""

__version__ = "0.1.0"

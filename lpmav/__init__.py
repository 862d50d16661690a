"""lpmav: output-feedback drone navigation from per-cell robust LPs."""
__version__ = "0.1.0"

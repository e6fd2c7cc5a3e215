"""rasterio, imported for local files (:mod:`uavmission.terrain` reads DEMs with it)."""

from __future__ import annotations

__all__ = ["import_rasterio"]


def import_rasterio():
    """rasterio, for local files: its ``rasterio.session`` imports boto3 at import time when it is
    installed (a third of a second, for an AWS session that only ``s3://`` paths use; uavmission
    reads local DEMs).  So boto3 is kept out of that one import, and stays importable after it."""
    import sys

    if "rasterio" in sys.modules or "boto3" in sys.modules:
        import rasterio

        return rasterio
    sys.modules["boto3"] = None  # type: ignore[assignment]  # makes "import boto3" fail here alone
    try:
        import rasterio
    finally:
        if sys.modules.get("boto3", 0) is None:
            del sys.modules["boto3"]
    return rasterio

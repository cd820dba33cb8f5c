"""``horizon-nav dem-resample``: a DEM at a coarser pixel size, for "map != truth" studies.

The realistic batch case traces the truth on a fine DEM and predicts from a coarser map of the
same area (the paper's 118 m). Heights are block-averaged (GDAL's ``average``; a map maker
filters before decimating) in the source's own CRS, written as float32 metres with the
source's nodata, so scale and offset are applied once, here.
"""

from __future__ import annotations

import math
import os
from pathlib import Path


def resample(src_path: Path, out_path: Path, pixel_m: float) -> dict[str, float | str]:
    """Write ``out_path`` (GeoTIFF) at ``pixel_m`` metres per pixel; returns a summary."""
    import numpy as np
    import rasterio
    from rasterio.enums import Resampling
    from rasterio.transform import Affine
    from rasterio.warp import reproject

    if not src_path.is_file():
        raise FileNotFoundError(f"DEM not found: {src_path}")
    if not (pixel_m > 0.0 and math.isfinite(pixel_m)):
        raise ValueError(f"--pixel-m must be a positive number, got {pixel_m}")
    with rasterio.open(src_path) as src:
        if not src.crs or not src.crs.is_projected:
            raise ValueError(
                f"{src_path}: dem-resample works on projected DEMs (metres per pixel); this one "
                f"is in {src.crs}. Reproject it first (e.g. gdalwarp -t_srs)"
            )
        src_px = abs(src.transform.a)
        if pixel_m <= src_px:
            raise ValueError(
                f"--pixel-m {pixel_m} is not coarser than the source's {src_px:.3g} m pixels"
            )
        scale = float(src.scales[0] or 1.0)
        offset = float(src.offsets[0] or 0.0)
        data = src.read(1, masked=True).astype(np.float64) * scale + offset
        nodata = -3.0e38
        heights = np.where(np.ma.getmaskarray(data), np.nan, np.ma.getdata(data))
        width = max(1, int(src.width * src_px // pixel_m))
        height = max(1, int(src.height * src_px // pixel_m))
        t = src.transform
        dst_t = Affine(pixel_m * np.sign(t.a), 0.0, t.c, 0.0, pixel_m * np.sign(t.e), t.f)
        out = np.full((height, width), np.nan, dtype=np.float32)
        reproject(
            heights.astype(np.float32), out, src_transform=t, src_crs=src.crs,
            src_nodata=np.nan, dst_transform=dst_t, dst_crs=src.crs, dst_nodata=np.nan,
            resampling=Resampling.average,
        )  # fmt: skip
        profile = {
            "driver": "GTiff", "height": height, "width": width, "count": 1,
            "dtype": "float32", "crs": src.crs, "transform": dst_t, "nodata": nodata,
            "compress": "deflate",
        }  # fmt: skip
        tmp = out_path.with_name(f".{out_path.name}.tmp")
        try:
            with rasterio.open(tmp, "w", **profile) as dst:
                dst.write(np.where(np.isfinite(out), out, nodata).astype(np.float32), 1)
            os.replace(tmp, out_path)
        except (OSError, rasterio.errors.RasterioIOError) as exc:
            tmp.unlink(missing_ok=True)
            raise OSError(
                f"cannot write {out_path}: {exc}; free space or choose another --out"
            ) from exc
    return {
        "source": str(src_path),
        "out": str(out_path),
        "source_pixel_m": src_px,
        "pixel_m": pixel_m,
        "shape": f"{height} x {width}",
        "mean_source_m": float(np.nanmean(heights)),
        "mean_out_m": float(np.nanmean(out)),
    }

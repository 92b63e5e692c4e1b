"""Helpers of the terrain tests: DEM files written the way a user's GIS would."""


def write_geotiff(path, data, *, crs, transform, nodata=None, **options):
    """Write one band the way a user's GIS would (rasterio, north-up)."""
    import rasterio

    scales = options.pop("scales", None)
    offsets = options.pop("offsets", None)
    with rasterio.open(path, "w", driver="GTiff", width=data.shape[1], height=data.shape[0],
                       count=1, dtype=data.dtype.name, crs=crs, transform=transform,
                       nodata=nodata, **options) as dst:
        dst.write(data, 1)
        if scales is not None:
            dst.scales = scales
        if offsets is not None:
            dst.offsets = offsets
    return path
